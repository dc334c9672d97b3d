"""docs/parameters.md: the node, topic and parameter reference, generated from the nodes themselves so that it
cannot drift.

    python -m fc_impedance.tools.parameter_reference                            print the generated section
    python -m fc_impedance.tools.parameter_reference --check docs/parameters.md exit 1 with a diff if it differs
    python -m fc_impedance.tools.parameter_reference --write docs/parameters.md rewrite that section only

Each node class of NODES is instantiated in a private rclpy Context, with its default parameters (the recorder, which
refuses to start without ``output``, gets a temporary bag directory; that parameter is listed as required), and what
it declares is read back with ``describe_parameters`` and ``get_parameter``: name, type, default, read-only, range and
description. The topic and service tables come from a second instantiation with ``use_sim_time:=true`` (as every
scenario file sets it), from the nodes' own publishers, subscriptions and services, with their QoS. The recorder is
left out of those tables: it subscribes to whatever its ``topics`` parameter names.

The section sits between BEGIN_MARKER and END_MARKER in the document; nothing outside them is touched.
"""

import argparse
import difflib
import importlib
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from fc_impedance.core.errors import FcImpedanceError
from fc_impedance.tools.cli import exits_cleanly

BEGIN_MARKER = '<!-- parameter-reference:begin -->'
END_MARKER = '<!-- parameter-reference:end -->'
REGENERATE = 'python -m fc_impedance.tools.parameter_reference --write docs/parameters.md'

#: Parameters rclpy declares on every node: not listed per node.
BUILTIN_PARAMETERS = ('use_sim_time', 'start_type_description_service')
#: Topics and services every rclpy node has.
BUILTIN_TOPICS = ('/rosout', '/parameter_events')
BUILTIN_SERVICE_SUFFIXES = ('/describe_parameters', '/get_parameter_types', '/get_parameters', '/list_parameters',
                            '/set_parameters', '/set_parameters_atomically', '/get_type_description')


@dataclass(frozen=True)
class NodeEntry:
    """A node of the package: its executable (= node name), class, and what it needs to start with defaults."""

    executable: str
    module: str
    class_name: str
    #: Parameters without a usable default: set to a temporary value to start the node, listed as required.
    required: tuple = ()
    #: Part of the topic and service tables.
    in_graph_tables: bool = True

    def node_class(self):
        return getattr(importlib.import_module(self.module), self.class_name)


NODES = (
    NodeEntry('simulator', 'fc_sim.nodes.simulator_node', 'SimulatorNode'),
    NodeEntry('impedance_controller', 'fc_impedance.nodes.controller_node', 'ImpedanceControllerNode'),
    NodeEntry('trajectory', 'fc_impedance.nodes.trajectory_node', 'TrajectoryNode'),
    NodeEntry('recorder', 'fc_impedance.nodes.recorder_node', 'Recorder', required=('output',),
              in_graph_tables=False),
    NodeEntry('description', 'fc_impedance.nodes.description_node', 'DescriptionNode'),
    NodeEntry('visualizer', 'fc_impedance.nodes.visualizer_node', 'VisualizerNode'),
)

_TYPE_NAMES = {1: 'bool', 2: 'integer', 3: 'double', 4: 'string', 5: 'byte[]', 6: 'bool[]', 7: 'integer[]',
               8: 'double[]', 9: 'string[]'}  # rcl_interfaces/msg/ParameterType
_FLOAT_BOUND = 1e300  # ros_parameters writes +-sys.float_info.max for an open side
_INT_BOUND = 2**62


# ---- gathering --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ParameterRow:
    name: str
    type_name: str
    default: str
    read_only: bool
    constraints: str
    description: str


@dataclass(frozen=True)
class Endpoint:
    node: str
    qos: str


def _make_nodes(context, entries, bag_dir: Path):
    from rclpy.parameter import Parameter

    nodes = []
    try:
        for entry in entries:
            overrides = [Parameter(name, value=str(bag_dir / f'{entry.executable}_{name}')) for name in entry.required]
            nodes.append((entry, entry.node_class()(context=context, parameter_overrides=overrides)))
    except BaseException:
        _destroy(nodes)
        raise
    return nodes


def _destroy(nodes) -> None:
    for _, node in reversed(nodes):
        node.destroy_node()


def _in_context(args, entries, gather):
    """``gather(nodes)`` over the entries' nodes made in a private Context initialised with ``args``."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(args=args, context=context)
    try:
        with tempfile.TemporaryDirectory(prefix='fc_parameter_reference_') as bag_dir:
            nodes = _make_nodes(context, entries, Path(bag_dir))
            try:
                return gather(nodes)
            finally:
                _destroy(nodes)
    finally:
        context.try_shutdown()


def _parameter_rows(entry, node) -> list:
    names = [name for name in node.list_parameters([], 0).names if name not in BUILTIN_PARAMETERS]
    rows = []
    for name, descriptor in zip(names, node.describe_parameters(names), strict=True):
        default = '*required*' if name in entry.required else f'`{format_value(node.get_parameter(name).value)}`'
        rows.append(ParameterRow(name, _TYPE_NAMES.get(descriptor.type, '?'), default, descriptor.read_only,
                                 format_constraints(descriptor), ' '.join(descriptor.description.split())))
    return rows


def gather_parameters(entries=NODES) -> dict:
    """executable -> [ParameterRow], in declaration order."""
    return _in_context(['--ros-args'], entries,
                       lambda nodes: {entry.executable: _parameter_rows(entry, node) for entry, node in nodes})


def _graph(nodes):
    topics, services = {}, {}
    for entry, node in nodes:
        name = entry.executable
        for kind, endpoints in (('pub', node.publishers), ('sub', node.subscriptions)):
            for endpoint in endpoints:
                topic = endpoint.topic_name
                if topic in BUILTIN_TOPICS:
                    continue
                row = topics.setdefault(topic, {'type': type_name(endpoint.msg_type), 'pub': [], 'sub': []})
                row[kind].append(Endpoint(name, format_qos(endpoint.qos_profile)))
        for service in node.services:
            if service.service_name.endswith(BUILTIN_SERVICE_SUFFIXES):
                continue
            services[service.service_name] = (type_name(service.srv_type), name)
    return topics, services


def gather_graph(entries=NODES):
    """({topic: {'type', 'pub': [Endpoint], 'sub': [Endpoint]}}, {service: (type, node)}) on sim time."""
    return _in_context(['--ros-args', '-p', 'use_sim_time:=true'], [e for e in entries if e.in_graph_tables], _graph)


# ---- formatting -------------------------------------------------------------------------------------------------

def type_name(cls) -> str:
    """'pkg/msg/Name' (or srv) of an rclpy interface class."""
    parts = cls.__module__.split('.')
    return f'{parts[0]}/{parts[1]}/{cls.__name__}'


def format_value(value) -> str:
    """A parameter value as one would write it in a ROS parameter file."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return value if value else "''"
    if isinstance(value, (int, float)):
        return repr(value)
    return '[' + ', '.join(format_value(v) for v in value) + ']'


def _bound(value, limit) -> str:
    if value >= limit:
        return 'inf'
    if value <= -limit:
        return '-inf'
    return f'{value:g}'


def format_constraints(descriptor) -> str:
    parts = []
    for bounds, limit in ((descriptor.floating_point_range, _FLOAT_BOUND), (descriptor.integer_range, _INT_BOUND)):
        for r in bounds:
            text = f'[{_bound(r.from_value, limit)}, {_bound(r.to_value, limit)}]'
            if r.step and not (limit == _INT_BOUND and r.step == 1):
                text += f' step {r.step:g}'
            parts.append(text)
    if descriptor.additional_constraints:
        parts.append(descriptor.additional_constraints)
    return '; '.join(parts)


def format_qos(qos) -> str:
    reliability = qos.reliability.name.lower().replace('_', ' ')
    durability = qos.durability.name.lower().replace('_', ' ')
    history = f'depth {qos.depth}' if qos.history.name == 'KEEP_LAST' else 'keep all'
    return f'{reliability}, {durability}, {history}'


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def render(parameters: dict, topics: dict, services: dict, entries=NODES) -> str:
    """The Markdown between the markers (without them), ending in a newline."""
    lines = [f'<!-- Generated from the nodes by `{REGENERATE}`; edit the nodes, not this section. -->', '',
             '### Topics', '',
             'The graph on sim time (`use_sim_time: true`, as in every scenario file); QoS per endpoint as '
             'reliability, durability, history depth. The recorder (not listed) subscribes to its `topics`.', '',
             '| Topic | Type | Published by | Subscribed by |', '|---|---|---|---|']
    for topic in sorted(topics):
        row = topics[topic]
        cells = ['<br>'.join(f'`{e.node}` ({e.qos})' for e in row[kind]) or '—' for kind in ('pub', 'sub')]
        lines.append(f'| `{topic}` | {row["type"]} | {cells[0]} | {cells[1]} |')
    lines += ['', '### Services', '', '| Service | Type | Node |', '|---|---|---|']
    for service in sorted(services):
        srv_type, node = services[service]
        lines.append(f'| `{service}` | {srv_type} | `{node}` |')
    lines += ['', '### Parameters', '',
              'Defaults as declared; every node also has `use_sim_time` (bool, default false). Read-only parameters '
              'are set at start-up only (`--ros-args -p name:=value` or `--params-file`); the others can be set while '
              'the node runs (`ros2 param set /node name value`).']
    for entry in entries:
        lines += ['', f'#### `{entry.executable}` ({entry.module}.{entry.class_name})', '',
                  '| Parameter | Type | Default | Read-only | Range / constraints | Description |',
                  '|---|---|---|---|---|---|']
        for row in parameters[entry.executable]:
            lines.append(f'| `{row.name}` | {row.type_name} | {_cell(row.default)} | '
                         f'{"yes" if row.read_only else "no"} | {_cell(row.constraints)} | {_cell(row.description)} |')
    return '\n'.join(lines) + '\n'


def generate(entries=NODES) -> str:
    """The reference section as the nodes declare it now."""
    topics, services = gather_graph(entries)
    return render(gather_parameters(entries), topics, services, entries)


# ---- the document -------------------------------------------------------------------------------------------------

def split_document(text: str, source='the document'):
    """(before, section, after): the text up to and including BEGIN_MARKER's line, between, and from END_MARKER."""
    begin, end = text.find(BEGIN_MARKER), text.find(END_MARKER)
    if begin < 0 or end < 0 or end < begin or text.count(BEGIN_MARKER) != 1 or text.count(END_MARKER) != 1:
        raise FcImpedanceError(f'{source} must hold the line {BEGIN_MARKER} once and, after it, the line '
                               f'{END_MARKER} once: the generated reference goes between them')
    newline = text.find('\n', begin, end)
    start = newline + 1 if newline >= 0 else begin + len(BEGIN_MARKER)
    return text[:start], text[start:end], text[end:]


def document_section(path) -> str:
    return split_document(Path(path).read_text(encoding='utf-8'), str(path))[1]


def check(path, generated: str) -> int:
    """0 if the document's section is ``generated``, else print a unified diff and return 1."""
    current = document_section(path)
    if current == generated:
        return 0
    diff = difflib.unified_diff(current.splitlines(keepends=True), generated.splitlines(keepends=True),
                                f'{path} (reference section)', 'generated from the nodes')
    sys.stdout.writelines(diff)
    print(f'\n{path}: the parameter reference is out of date: run {REGENERATE}', file=sys.stderr)
    return 1


def write(path, generated: str) -> bool:
    """Put ``generated`` between the markers of ``path``; True if the file changed."""
    path = Path(path)
    text = path.read_text(encoding='utf-8')
    before, current, after = split_document(text, str(path))
    if current == generated:
        return False
    path.write_text(before + generated + after, encoding='utf-8')
    return True


@exits_cleanly
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='python -m fc_impedance.tools.parameter_reference',
                                     description='Generate the reference of the nodes\' topics, services and '
                                                 'parameters from the nodes themselves.')
    group = parser.add_mutually_exclusive_group()
    group.add_argument('--check', metavar='DOCUMENT', type=Path,
                       help='exit 1 with a diff if the section between the markers differs from the generated one')
    group.add_argument('--write', metavar='DOCUMENT', type=Path, help='rewrite the section between the markers')
    args = parser.parse_args(argv)
    path = args.check or args.write
    if path is not None:
        document_section(path)  # fail on a missing file or missing markers before starting any node
    generated = generate()
    if args.check:
        return check(args.check, generated)
    if args.write:
        print(f'{args.write}: {"updated" if write(args.write, generated) else "already up to date"}')
        return 0
    sys.stdout.write(generated)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
