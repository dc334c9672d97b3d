"""docs/parameters.md, the node, topic and parameter reference, is what the nodes declare (so it cannot drift), and
the tool that generates it rewrites only its own section."""

from pathlib import Path

import pytest
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from fc_impedance.core.errors import FcImpedanceError
from fc_impedance.tools import parameter_reference as reference

REFERENCE = Path(__file__).resolve().parents[1] / 'docs' / 'parameters.md'


@pytest.fixture(scope='module')
def generated():
    return reference.generate()


@pytest.mark.ros
def test_the_documented_reference_is_the_one_the_nodes_generate(generated):
    assert reference.document_section(REFERENCE) == generated, (
        f'docs/parameters.md is out of date: run {reference.REGENERATE}')


@pytest.mark.ros
def test_every_node_topic_and_parameter_is_in_the_reference(generated):
    for entry in reference.NODES:
        assert f'#### `{entry.executable}` ({entry.module}.{entry.class_name})' in generated
    for needle in ('| `mode` | string | `hogan` | no | one of: hogan, force_cancel, adaptive |',
                   '| `output` | string | *required* | yes |',
                   '| `urdf_path` | string | `\'\'` | yes |',
                   '| `/robot_description` | std_msgs/msg/String | `description` (reliable, transient local, '
                   'depth 1) |',
                   '| `/fc_impedance/markers` | visualization_msgs/msg/MarkerArray |',
                   '| `/simulator/reset` | std_srvs/srv/Trigger | `simulator` |'):
        assert needle in generated, needle
    assert '`use_sim_time`' not in generated.split('### Parameters')[1].split('####')[1]  # builtins left out
    assert '/rosout' not in generated and '/describe_parameters' not in generated


def test_write_replaces_only_the_section_and_check_reports_a_difference(tmp_path, capsys):
    path = tmp_path / 'README.md'
    before = '# Title\n\ntext above\n' + reference.BEGIN_MARKER + '\n'
    after = reference.END_MARKER + '\n\ntext below\n'
    path.write_text(before + 'stale\n' + after)
    assert reference.check(path, 'fresh\n') == 1
    assert '-stale' in capsys.readouterr().out
    assert reference.write(path, 'fresh\n') is True
    assert path.read_text() == before + 'fresh\n' + after
    assert reference.check(path, 'fresh\n') == 0
    assert reference.write(path, 'fresh\n') is False


def test_a_readme_without_the_markers_is_refused_with_what_to_add(tmp_path):
    path = tmp_path / 'README.md'
    path.write_text('# no markers\n')
    with pytest.raises(FcImpedanceError, match='parameter-reference:begin'):
        reference.document_section(path)
    assert reference.main(['--check', str(path)]) == 2  # one line on stderr, no node started
    path.write_text(f'{reference.END_MARKER}\n{reference.BEGIN_MARKER}\n')
    with pytest.raises(FcImpedanceError):
        reference.split_document(path.read_text())


def test_values_and_ranges_are_written_as_in_a_parameter_file():
    assert reference.format_value(True) == 'true'
    assert reference.format_value('') == "''"
    assert reference.format_value([0.5, 1e-09]) == '[0.5, 1e-09]'
    assert reference.format_value(['joint1', 'joint2']) == '[joint1, joint2]'
    open_high = ParameterDescriptor(floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1.7e308)],
                                    additional_constraints='one of: a, b')
    assert reference.format_constraints(open_high) == '[0, inf]; one of: a, b'
    integers = ParameterDescriptor(integer_range=[IntegerRange(from_value=1, to_value=10, step=1)])
    assert reference.format_constraints(integers) == '[1, 10]'
    assert reference._cell('|w| <= 1') == '\\|w\\| <= 1'
