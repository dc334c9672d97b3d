"""ROS parameters of the nodes: descriptors from the core's tables, the parameter file read the ROS way, and live
changes through the SetParameters service (what `ros2 param set` calls): validated, rejected with a reason, or
applied with their side effects (the /wall/wrench subscription follows the mode)."""

import math

import numpy as np
import pytest
import rclpy
from conftest import CONFIG
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.parameters import CONTROLLER_SPECS, TRAJECTORY_SPECS, ParameterSpec
from fc_impedance.nodes import WRENCH_TOPIC
from fc_impedance.nodes.controller_node import ImpedanceControllerNode
from fc_impedance.nodes.ros_parameters import candidate_values, descriptor_for, read_specs
from fc_impedance.nodes.trajectory_node import TrajectoryNode
from fc_sim.core.scenario import SIMULATOR_SPECS, load_scenario
from fc_sim.nodes.simulator_node import SimulatorNode

pytestmark = pytest.mark.ros

NODES = [(SimulatorNode, SIMULATOR_SPECS), (ImpedanceControllerNode, CONTROLLER_SPECS),
         (TrajectoryNode, TRAJECTORY_SPECS)]


# ---- descriptors ----------------------------------------------------------------------------------------------

def test_descriptor_ranges_from_minimum_and_maximum():
    floating = descriptor_for(ParameterSpec('a', 1.0, 'a float', 0.5, 2.0))
    assert floating.description == 'a float' and not floating.read_only
    (fp_range,) = floating.floating_point_range
    assert (fp_range.from_value, fp_range.to_value, fp_range.step) == (0.5, 2.0, 0.0)
    integer = descriptor_for(ParameterSpec('b', 4, 'an int', 1, 10, read_only=True))
    (int_range,) = integer.integer_range
    assert (int_range.from_value, int_range.to_value, int_range.step) == (1, 10, 0) and integer.read_only
    choice = descriptor_for(ParameterSpec('c', 'x', 'a choice', choices=('x', 'y')))
    assert choice.additional_constraints == 'one of: x, y' and not choice.floating_point_range
    array = descriptor_for(ParameterSpec('d', [1.0], 'an array', 0.0, 5.0))
    assert not array.floating_point_range and 'each entry in [0, 5]' in array.additional_constraints


@pytest.mark.parametrize('node_class, specs', NODES, ids=lambda value: getattr(value, '__name__', ''))
def test_every_parameter_is_declared_with_the_descriptor_of_its_spec(ros_nodes, node_class, specs):
    node = ros_nodes.add(node_class(context=ros_nodes.context))
    for spec in specs:
        descriptor = node.describe_parameter(spec.name)
        assert descriptor.description == spec.description, spec.name
        assert descriptor.read_only == spec.read_only, spec.name
        scalar_number = isinstance(spec.default, (int, float)) and not isinstance(spec.default, bool)
        if spec.minimum is not None and scalar_number:
            (bounds,) = descriptor.integer_range or descriptor.floating_point_range
            assert (bounds.from_value, bounds.to_value, bounds.step) == (spec.minimum, spec.maximum, 0), spec.name
        if spec.choices:
            assert all(choice in descriptor.additional_constraints for choice in spec.choices)
        assert descriptor.type != ParameterType.PARAMETER_NOT_SET


def test_nodes_read_their_own_section_of_the_parameter_file():
    path = CONFIG / 'case2_adaptive.yaml'
    scenario = load_scenario(path)
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=context)
    nodes = []
    try:
        nodes = [SimulatorNode(context=context), ImpedanceControllerNode(context=context),
                 TrajectoryNode(context=context)]
        expected = (scenario.simulator, scenario.controller, scenario.trajectory)
        for node, specs, values in zip(nodes, (SIMULATOR_SPECS, CONTROLLER_SPECS, TRAJECTORY_SPECS), expected,
                                       strict=True):
            assert read_specs(node, specs) == values, node.get_name()
        assert nodes[1].mode == 'adaptive' and not nodes[1].has_wrench_subscription
        assert nodes[1].get_parameter('use_sim_time').value is True  # the /** section
        # The simulator is the clock: it does not follow /clock itself.
        assert nodes[0].get_parameter('use_sim_time').value is False
    finally:
        for node in nodes:
            node.destroy_node()
        context.try_shutdown()


def test_candidate_values_check_types_and_ranges_and_ignore_foreign_names():
    current = {'radius': 0.2, 'kind': 'circle'}
    specs = [spec for spec in TRAJECTORY_SPECS if spec.name in current]
    assert candidate_values(current, specs, [Parameter('radius', value=0.3),
                                             Parameter('use_sim_time', value=True)]) == {'radius': 0.3,
                                                                                          'kind': 'circle'}
    with pytest.raises(ConfigurationError, match='radius must be <= 100'):
        candidate_values(current, specs, [Parameter('radius', value=1000.0)])
    with pytest.raises(ConfigurationError, match='kind must be one of circle, fixed_point'):
        candidate_values(current, specs, [Parameter('kind', value='square')])


# ---- live changes through the parameter services --------------------------------------------------------------

@pytest.fixture
def controller(ros_nodes):
    """A hogan-mode controller and a parameter client on it (the SetParameters service)."""
    node = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context))
    client_node = ros_nodes.add(Node('test_parameter_client', context=ros_nodes.context))
    client = AsyncParameterClient(client_node, 'impedance_controller')
    assert client.wait_for_services(timeout_sec=60.0)
    return node, client_node, client


def _set(ros_nodes, client, name, value):
    (result,) = ros_nodes.wait(client.set_parameters([Parameter(name, value=value)])).results
    return result


def _get(ros_nodes, client, name):
    (value,) = ros_nodes.wait(client.get_parameters([name])).values
    value = parameter_value_to_python(value)
    return value if isinstance(value, (str, bool, int, float)) else list(value)


def _controller_wrench_subscriptions(client_node):
    return sum(info.node_name == 'impedance_controller'
               for info in client_node.get_subscriptions_info_by_topic(WRENCH_TOPIC))


def test_wrench_subscription_follows_the_mode(ros_nodes, controller):
    node, client_node, client = controller
    assert node.mode == 'hogan' and node.has_wrench_subscription
    assert ros_nodes.spin_until(lambda: _controller_wrench_subscriptions(client_node) == 1)
    for mode, subscribed in (('force_cancel', 0), ('adaptive', 0), ('hogan', 1), ('adaptive', 0)):
        result = _set(ros_nodes, client, 'mode', mode)
        assert result.successful, result.reason
        assert node.mode == mode and node.has_wrench_subscription == bool(subscribed)
        assert ros_nodes.spin_until(lambda s=subscribed: _controller_wrench_subscriptions(client_node) == s), mode
        assert _get(ros_nodes, client, 'mode') == mode


@pytest.mark.parametrize('name, value, reason', [
    ('mode', 'impedance', 'must be one of hogan, force_cancel, adaptive'),
    ('impedance.stiffness', [3.0e7, 3.0e7], 'too slow for the target impedance'),
    ('impedance.inertia', [0.15, -1.0], 'positive definite'),
    ('impedance.damping', [100.0], 'give 2 values'),
    ('adaptive.lyapunov_q', [1.0] * 16, 'symmetric positive definite'),
    ('adaptive.gamma', -1.0, 'adaptive.gamma'),
    ('impedance.damping', [100, 100], 'Wrong parameter type'),
    ('control_rate_hz', 250.0, 'read-only'),
    ('stability.contact_stiffness', math.nan, 'contact_stiffness'),
])
def test_an_invalid_value_is_rejected_with_a_reason_and_the_old_value_stays(ros_nodes, controller, name, value,
                                                                             reason):
    node, _, client = controller
    before = _get(ros_nodes, client, name)
    stiffness = node.core._law.impedance.stiffness.copy()  # noqa: SLF001 (the law in use must not change either)
    result = _set(ros_nodes, client, name, value)
    assert not result.successful
    assert reason in result.reason
    assert _get(ros_nodes, client, name) == before
    assert node.mode == 'hogan' and node.has_wrench_subscription
    np.testing.assert_array_equal(node.core._law.impedance.stiffness, stiffness)  # noqa: SLF001


def test_gains_change_while_running_in_every_law(ros_nodes, controller):
    node, _, client = controller
    assert _set(ros_nodes, client, 'impedance.stiffness', [2000.0, 2500.0]).successful
    assert _set(ros_nodes, client, 'adaptive.gamma', 0.2).successful
    for mode in ('hogan', 'force_cancel', 'adaptive'):
        law = node.core.laws[mode]
        np.testing.assert_array_equal(np.diag(law.impedance.stiffness), [2000.0, 2500.0])
    assert node.core.laws['adaptive'].gamma == 0.2


def test_trajectory_shape_changes_live_and_bad_shapes_are_rejected(ros_nodes):
    node = ros_nodes.add(TrajectoryNode(context=ros_nodes.context))
    assert node.set_parameters([Parameter('radius', value=0.1)])[0].successful
    assert node._reference.path.radius == 0.1  # noqa: SLF001
    result = node.set_parameters([Parameter('center', value=[0.8])])[0]
    assert not result.successful and 'parameter center needs 2 or 3 values' in result.reason
    assert list(node.get_parameter('center').value) == [0.8, 1.0]


def test_simulator_rejects_live_changes_of_its_timing_and_accepts_the_wall(ros_nodes):
    node = ros_nodes.add(SimulatorNode(context=ros_nodes.context))
    result = node.set_parameters([Parameter('timing', value='realtime')])[0]
    assert not result.successful and 'read-only' in result.reason
    assert node.set_parameters([Parameter('wall.stiffness', value=1.0e4)])[0].successful
    assert node.plant.wall.stiffness == 1.0e4


def test_lockstep_without_clock_is_refused_at_start(ros_context):
    with pytest.raises(ConfigurationError, match='lockstep needs publish_clock'):
        SimulatorNode(context=ros_context, parameter_overrides=[Parameter('publish_clock', value=False)])


def test_the_joints_parameter_of_ros2_control_names_the_joints(ros_nodes, tmp_path):
    """``joints`` (JointGroupEffortController's name) sets the joint list in a parameter file and on a
    node; both set and different is refused with the reason."""
    import yaml
    document = yaml.safe_load((CONFIG / 'case1_force_cancel.yaml').read_text())
    for section in ('simulator', 'impedance_controller'):
        document[section]['ros__parameters']['joints'] = ['joint1', 'joint2']
    aliased = tmp_path / 'aliased.yaml'
    aliased.write_text(yaml.safe_dump(document))
    scenario = load_scenario(aliased)
    assert scenario.controller['joint_names'] == scenario.simulator['joint_names'] == ['joint1', 'joint2']
    document['impedance_controller']['ros__parameters']['joint_names'] = ['a', 'b']
    aliased.write_text(yaml.safe_dump(document))
    with pytest.raises(ConfigurationError, match='joints .* and joint_names .* differ'):
        load_scenario(aliased)
    node = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('joints', value=['joint2', 'joint1'])]))
    assert node.core.params['joint_names'] == ['joint2', 'joint1']  # the effort command's order
    with pytest.raises(ConfigurationError, match='distinct joints'):
        ImpedanceControllerNode(context=ros_nodes.context, parameter_overrides=[
            Parameter('joints', value=['joint1', 'joint1'])])


def _section_overrides(path, section):
    """Parameters of ``section`` (and /**) of a parameter file as overrides: nested keys joined with dots."""
    import yaml
    document = yaml.safe_load(path.read_text())

    def flatten(values, prefix=''):
        for key, value in values.items():
            if isinstance(value, dict):
                yield from flatten(value, f'{prefix}{key}.')
            else:
                yield Parameter(f'{prefix}{key}', value=value)
    merged = {**document['/**']['ros__parameters'], **document[section]['ros__parameters']}
    return list(flatten(merged))


def test_a_singular_null_space_posture_is_refused_when_the_controller_starts(ros_nodes):
    """Bad input: ``nullspace.posture`` (read-only: set when the node starts) at a configuration where the
    Panda's pose task is singular: the node refuses to start with the reason; a regular one is taken."""
    overrides = _section_overrides(CONFIG / 'panda_wall_force_cancel.yaml', 'impedance_controller')
    with pytest.raises(ConfigurationError, match=r"task 'pose' is singular at the null-space posture .*manipulab"):
        ImpedanceControllerNode(context=ros_nodes.context,
                                parameter_overrides=[*overrides, Parameter('nullspace.posture', value=[0.0] * 7)])
    start = [0.0, -0.1872, 0.0, -2.0933, 0.0, 1.9061, 0.7854]
    node = ros_nodes.add(ImpedanceControllerNode(
        context=ros_nodes.context, parameter_overrides=[*overrides, Parameter('nullspace.posture', value=start)]))
    assert node.core.params['nullspace.posture'] == start
