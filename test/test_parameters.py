"""ROS 2 parameter files: reading, checking against the parameter tables, and building a scenario from them."""

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.core.laws import AdaptiveLaw, ForceCancelLaw, HoganLaw
from fc_impedance.core.parameters import (
    CONTROLLER_SPECS,
    TRAJECTORY_SPECS,
    ParameterSpec,
    load_parameter_file,
    resolve_parameters,
)
from fc_sim.core.scenario import SIMULATOR_SPECS, load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'
SCENARIO_FILES = ('case1_hogan', 'case1_force_cancel', 'case2_adaptive')


@pytest.fixture(scope='module')
def hogan_document():
    return yaml.safe_load((CONFIG / 'case1_hogan.yaml').read_text())


def write_variant(tmp_path, document, edit, name='variant'):
    """Write ``document`` after ``edit(document)`` (on a deep copy) as tmp_path/<name>.yaml."""
    document = copy.deepcopy(document)
    edit(document)
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def params(document, node):
    return document[node]['ros__parameters']


# ---- the shipped files -----------------------------------------------------------------------------------------

@pytest.mark.parametrize('name', SCENARIO_FILES)
def test_shipped_scenarios_load(name):
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    assert scenario.name == name
    assert scenario.simulator['control_rate_hz'] == 1000.0 == scenario.controller['control_rate_hz']
    assert scenario.steps == 10000
    np.testing.assert_array_equal(scenario.simulator['initial_positions'], [0.0022, 1.5019])
    law = scenario.law()
    assert isinstance(law, {'case1_hogan': HoganLaw, 'case1_force_cancel': ForceCancelLaw,
                            'case2_adaptive': AdaptiveLaw}[name])
    np.testing.assert_array_equal(law.impedance.inertia, np.diag([0.15, 0.15]))
    np.testing.assert_array_equal(law.impedance.damping, np.diag([100.0, 100.0]))
    np.testing.assert_array_equal(law.impedance.stiffness, np.diag([3000.0, 3000.0]))
    wall = scenario.wall()
    assert (wall.position_x, wall.stiffness, wall.damping) == (0.95, 5.0e4, 0.0)


def test_load_parameter_file_flattens_and_separates_shared():
    parameter_file = load_parameter_file(CONFIG / 'case2_adaptive.yaml')
    assert parameter_file.node_names() == ['simulator', 'impedance_controller', 'trajectory']
    assert parameter_file.sections[0] == ('**', {'use_sim_time': True, 'control_rate_hz': 1000.0})
    controller, own = parameter_file.values_for('impedance_controller')
    assert 'control_rate_hz' in controller and 'control_rate_hz' not in own
    assert controller['adaptive.basis_terms'] == 21
    assert controller['impedance.stiffness'] == [3000.0, 3000.0]
    assert len(controller['adaptive.lyapunov_q']) == 16
    assert parameter_file.values_for('simulator')[0]['wall.point'] == [0.95, 0.0, 0.0]


def test_namespaced_node_name_is_accepted(tmp_path, hogan_document):
    def edit(document):
        document['/sim_ns/simulator'] = document.pop('simulator')
    scenario = load_scenario(write_variant(tmp_path, hogan_document, edit))
    assert scenario.simulator['wall.stiffness'] == 5.0e4


# ---- malformed files -------------------------------------------------------------------------------------------

def test_yaml_syntax_error_names_file_and_line(tmp_path):
    path = tmp_path / 'broken.yaml'
    path.write_text('simulator:\n'
                    '  ros__parameters:\n'
                    '    duration_s: 1.0\n'
                    '    wall: {position_x: 0.95\n'
                    '    stiffness: 3\n'
                    'trajectory:\n'
                    '  ros__parameters:\n'
                    '    radius: 0.2\n')
    for load in (load_parameter_file, load_scenario):
        with pytest.raises(ConfigurationError) as info:
            load(path)
        message = str(info.value)
        assert str(path) in message
        assert 'line 5' in message


def test_missing_file_is_configuration_error(tmp_path):
    with pytest.raises(ConfigurationError, match='cannot read parameter file .*nowhere.yaml'):
        load_parameter_file(tmp_path / 'nowhere.yaml')


@pytest.mark.parametrize('text', ['', '- 1\n- 2\n', 'just a string\n'])
def test_document_that_is_not_a_mapping(tmp_path, text):
    path = tmp_path / 'flat.yaml'
    path.write_text(text)
    with pytest.raises(ConfigurationError, match='must map node names'):
        load_parameter_file(path)


@pytest.mark.parametrize('body', [
    {'duration_s': 1.0},
    {'ros__parameters': {'duration_s': 1.0}, 'extra': 1},
    {'ros__parameters': [1, 2]},
    'ros__parameters',
])
def test_section_without_ros_parameters(tmp_path, hogan_document, body):
    def edit(document):
        document['simulator'] = body
    path = write_variant(tmp_path, hogan_document, edit)
    with pytest.raises(ConfigurationError, match="'simulator'.*ros__parameters") as info:
        load_scenario(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize('node, name', [
    ('impedance_controller', 'impedance.stifness'),
    ('simulator', 'wall.positon_x'),
    ('trajectory', 'raduis'),
])
def test_unknown_parameter_in_node_section_is_named(tmp_path, hogan_document, node, name):
    def edit(document):
        section = params(document, node)
        head, _, tail = name.partition('.')
        if tail:
            section.setdefault(head, {})[tail] = 1.0
        else:
            section[name] = 1.0
    path = write_variant(tmp_path, hogan_document, edit)
    with pytest.raises(ConfigurationError) as info:
        load_scenario(path)
    message = str(info.value)
    assert name in message
    assert node in message
    assert str(path) in message


def test_shared_parameters_apply_where_declared_and_are_ignored_elsewhere(tmp_path, hogan_document):
    def edit(document):
        del params(document, 'simulator')['physics_substeps']
        del params(document, 'trajectory')['radius']
        shared = params(document, '/**')
        shared['physics_substeps'] = 7            # declared only by the simulator
        shared['some_other_package_option'] = 3   # declared by no node: ignored, as in ROS
        shared['radius'] = 0.15                   # declared only by the trajectory
        shared['joint_names'] = ['j_a', 'j_b']    # declared by simulator and controller, not by the trajectory
    scenario = load_scenario(write_variant(tmp_path, hogan_document, edit))
    assert scenario.simulator['physics_substeps'] == 7
    assert scenario.trajectory['radius'] == 0.15
    assert 'physics_substeps' not in scenario.controller
    assert 'some_other_package_option' not in scenario.simulator
    assert 'radius' not in scenario.simulator
    assert scenario.simulator['joint_names'] == ['j_a', 'j_b'] == scenario.controller['joint_names']
    assert 'joint_names' not in scenario.trajectory


def test_node_section_after_shared_overrides_it(tmp_path, hogan_document):
    """/** first, the node's section after it (the layout of the shipped files): the node's value wins, in ROS too."""
    def edit(document):
        params(document, '/**')['duration_s'] = 2.0
    assert list(hogan_document)[0] == '/**'
    scenario = load_scenario(write_variant(tmp_path, hogan_document, edit))
    assert scenario.simulator['duration_s'] == 10.0  # the simulator's own section sets 10.0


def test_shared_section_after_node_section_wins_as_in_ros(tmp_path):
    path = tmp_path / 'trailing_shared.yaml'
    text = (CONFIG / 'case1_hogan.yaml').read_text()
    shared, rest = text.split('simulator:', 1)
    path.write_text('simulator:' + rest + '\n' + shared.replace('use_sim_time: true', 'duration_s: 2.0'))
    assert load_parameter_file(path).node_names() == ['simulator', 'impedance_controller', 'trajectory']
    assert load_scenario(path).simulator['duration_s'] == 2.0


def test_exponent_without_dot_is_a_float_as_in_ros(tmp_path):
    path = tmp_path / 'exponent.yaml'
    path.write_text((CONFIG / 'case1_hogan.yaml').read_text().replace('stiffness: 50000.0', 'stiffness: 5e4'))
    scenario = load_scenario(path)
    assert scenario.simulator['wall.stiffness'] == 5.0e4


def test_use_sim_time_is_accepted_in_a_node_section(tmp_path, hogan_document):
    def edit(document):
        params(document, 'trajectory')['use_sim_time'] = True
    load_scenario(write_variant(tmp_path, hogan_document, edit))


# ---- wrong types and ranges ------------------------------------------------------------------------------------

@pytest.mark.parametrize('node, key, value, match', [
    ('trajectory', ('radius',), '0.2', "radius must be a number, got '0.2'"),              # string for a float
    ('simulator', ('physics_substeps',), 4.0, 'physics_substeps must be an integer, got 4.0'),  # float for an int
    ('trajectory', ('radius',), True, 'radius must be a number, got True'),                # bool for a number
    ('simulator', ('wall', 'stiffness'), False, 'wall.stiffness must be a number, got False'),
    ('impedance_controller', ('impedance', 'inertia'), [0.15, 'heavy'],
     "impedance.inertia must be a number, got 'heavy'"),
    ('impedance_controller', ('impedance', 'damping'), 100.0,
     'impedance.damping must be a non-empty list of float, got 100.0'),
    ('impedance_controller', ('mode',), 1, 'mode must be a string, got 1'),
    ('simulator', ('duration_s',), float('nan'), 'duration_s must be finite, got nan'),
])
def test_wrong_type_is_named(tmp_path, hogan_document, node, key, value, match):
    def edit(document):
        section = params(document, node)
        for part in key[:-1]:
            section = section[part]
        section[key[-1]] = value
    path = write_variant(tmp_path, hogan_document, edit)
    with pytest.raises(ConfigurationError) as info:
        load_scenario(path)
    assert match in str(info.value)
    assert str(path) in str(info.value)


@pytest.mark.parametrize('node, key, value, match', [
    ('trajectory', ('radius',), -0.2, r'radius must be >= 1e-06, got -0.2'),
    ('simulator', ('physics_substeps',), 0, r'physics_substeps must be >= 1, got 0'),
    ('simulator', ('wall', 'stiffness'), -5.0, r'wall.stiffness must be >= 0, got -5.0'),
    ('impedance_controller', ('adaptive', 'gamma'), 0.0, r'adaptive.gamma must be >= 1e-09, got 0.0'),
    ('/**', ('control_rate_hz',), 0.5, r'control_rate_hz must be >= 1, got 0.5'),
    ('simulator', ('duration_s',), -1.0, r'duration_s must be >= 0, got -1.0'),
])
def test_out_of_range_is_named(tmp_path, hogan_document, node, key, value, match):
    def edit(document):
        section = params(document, node)
        for part in key[:-1]:
            section = section.setdefault(part, {})
        section[key[-1]] = value
    with pytest.raises(ConfigurationError, match=match):
        load_scenario(write_variant(tmp_path, hogan_document, edit))


@pytest.mark.parametrize('field, value', [
    ('stiffness', [-3000.0, 3000.0]),
    ('damping', [100.0, 0.0]),
    ('inertia', [0.15, -0.15]),
])
def test_non_spd_impedance_is_named(tmp_path, hogan_document, field, value):
    def edit(document):
        params(document, 'impedance_controller')['impedance'][field] = value
    path = write_variant(tmp_path, hogan_document, edit)
    with pytest.raises(FcImpedanceError) as info:
        load_scenario(path)
    assert isinstance(info.value, ConfigurationError)
    message = str(info.value)
    assert field in message
    assert 'positive definite' in message
    bad = min(value)
    assert repr(bad) in message
    assert str(path) in message


def test_impedance_diagonal_needs_two_values(tmp_path, hogan_document):
    def edit(document):
        params(document, 'impedance_controller')['impedance']['stiffness'] = [3000.0, 3000.0, 3000.0]
    with pytest.raises(ConfigurationError, match='impedance.stiffness .*2 values'):
        load_scenario(write_variant(tmp_path, hogan_document, edit))


def test_unknown_mode(tmp_path, hogan_document):
    def edit(document):
        params(document, 'impedance_controller')['mode'] = 'bogus'
    with pytest.raises(ConfigurationError, match=r"mode must be one of hogan, force_cancel, adaptive; got 'bogus'"):
        load_scenario(write_variant(tmp_path, hogan_document, edit))


@pytest.mark.parametrize('node', ['simulator', 'impedance_controller', 'trajectory'])
def test_missing_node_section(tmp_path, hogan_document, node):
    def edit(document):
        del document[node]
    path = write_variant(tmp_path, hogan_document, edit)
    with pytest.raises(ConfigurationError, match=f'missing node section.*{node}') as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_unknown_node_section(tmp_path, hogan_document):
    def edit(document):
        document['simulatr'] = {'ros__parameters': {'duration_s': 1.0}}
    with pytest.raises(ConfigurationError, match='unknown node section.*simulatr'):
        load_scenario(write_variant(tmp_path, hogan_document, edit))


def test_control_rate_mismatch(tmp_path, hogan_document):
    def edit(document):
        params(document, 'simulator')['control_rate_hz'] = 500.0
    path = write_variant(tmp_path, hogan_document, edit)
    with pytest.raises(ConfigurationError, match=r'control_rate_hz differs.*simulator \(500\).*\(1000\)') as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_adaptive_weights_longer_than_basis(tmp_path):
    document = yaml.safe_load((CONFIG / 'case2_adaptive.yaml').read_text())

    def edit(document):
        params(document, 'impedance_controller')['adaptive']['basis_terms'] = 3
        params(document, 'impedance_controller')['adaptive']['initial_weights_x'] = [1.0, 2.0, 3.0, 4.0]
    with pytest.raises(ConfigurationError, match='initial_weights_x has 4 entries but the basis has only 3'):
        load_scenario(write_variant(tmp_path, document, edit))


def test_adaptive_even_basis_is_refused(tmp_path):
    document = yaml.safe_load((CONFIG / 'case2_adaptive.yaml').read_text())

    def edit(document):
        params(document, 'impedance_controller')['adaptive']['basis_terms'] = 20
    with pytest.raises(ConfigurationError, match='odd integer'):
        load_scenario(write_variant(tmp_path, document, edit))


def test_adaptive_non_spd_q_is_refused(tmp_path):
    document = yaml.safe_load((CONFIG / 'case2_adaptive.yaml').read_text())

    def edit(document):
        params(document, 'impedance_controller')['adaptive']['lyapunov_q'][0] = -1.0
    with pytest.raises(ConfigurationError, match='Q must be symmetric positive definite'):
        load_scenario(write_variant(tmp_path, document, edit))


# ---- the tables directly ---------------------------------------------------------------------------------------

def test_resolve_parameters_fills_defaults():
    resolved = resolve_parameters(TRAJECTORY_SPECS, {'radius': 0.3}, 'trajectory')
    assert {name: resolved[name] for name in ('kind', 'center', 'radius', 'period_s', 'start_phase')} == {
        'kind': 'circle', 'center': [0.8, 1.0], 'radius': 0.3, 'period_s': 10.0, 'start_phase': 0.0}
    assert set(resolved) == {spec.name for spec in TRAJECTORY_SPECS}
    controller = resolve_parameters(CONTROLLER_SPECS, {}, 'impedance_controller')
    assert controller['mode'] == 'hogan'
    assert controller['adaptive.basis_terms'] == 21
    simulator = resolve_parameters(SIMULATOR_SPECS, {}, 'simulator')
    assert simulator['physics_substeps'] == 4


def test_bool_parameter_rejects_integers():
    with pytest.raises(ConfigurationError, match='true or false'):
        ParameterSpec('flag', False, 'a bool').check(0)
