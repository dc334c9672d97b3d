"""A sweep SPEC: base scenario files, the parameters to vary, and the cases they expand to.

A SPEC is a YAML file::

    name: inertia_force_map              # default: the file's stem
    scenarios: [case1_force_cancel]      # names in the package's config/, or paths relative to the SPEC
    set:                                 # the same value in every case
      simulator.duration_s: 4.0
    vary:                                # axes in this order (figures: the first is x, the second y)
      impedance_controller.impedance.inertia:
        grid: {start: 0.05, stop: 0.5, num: 10, scale: log}   # or values: [...]
        entries: [0, 1]                  # a list parameter: the entries that take the value (default: all)
      simulator.wall.stiffness:
        values: [1.0e4, 5.0e4]
        also: [impedance_controller.stability.contact_stiffness]   # take the same value
    random:                              # each draw gives every listed parameter a value; draws x grid
      samples: 20
      seed: 1
      parameters:
        simulator.joint_armature: {uniform: [0.0, 0.2]}      # loguniform: [lo, hi], normal: [mean, std],
                                                             # choice: [a, b, ...]
    periods: 3                           # run this many reference periods; per-period metrics
    run_unstable: false                  # true: run the cases the sampled-stability check refuses
    predict: true                        # hogan / force_cancel: the target impedance's predicted peak force

Parameter names are ``<node>.<parameter>`` (node simulator, impedance_controller or trajectory) or
``/**.<parameter>`` (every node that declares it, as the ``/**`` section of a parameter file). Every name, value and
range is checked against the nodes' parameter tables here, before any case runs: a bad SPEC is one line.
"""

import difflib
import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.parameters import (
    CONTROLLER_SPECS,
    TRAJECTORY_SPECS,
    ParameterFile,
    load_parameter_file,
    read_yaml_file,
    resolve_parameters,
)
from fc_sim.core.scenario import NODE_NAMES, SIMULATOR_SPECS

NODE_SPECS = {'simulator': SIMULATOR_SPECS, 'impedance_controller': CONTROLLER_SPECS, 'trajectory': TRAJECTORY_SPECS}
ALL_NODES = '/**'
SPEC_KEYS = ('name', 'description', 'scenarios', 'set', 'vary', 'random', 'periods', 'run_unstable', 'predict')
DISTRIBUTIONS = ('uniform', 'loguniform', 'normal', 'choice')
#: Files whose content decides a case's numbers: a change in any of them makes finished rows stale for resume (a
#: module that a case's numbers come to depend on belongs here; figures and reports do not).
CODE_FOLDERS = ('fc_impedance/core', 'fc_sim/core')
CODE_FILES = ('fc_impedance/analysis/metrics.py',
              'fc_impedance/analysis/contact_prediction.py', 'fc_impedance/analysis/inertia_tuning.py',
              'fc_impedance/tools/reproduce.py', 'fc_impedance/tools/sweep_spec.py',
              'fc_impedance/tools/sweep_case.py')
SOURCE_ROOT = Path(__file__).resolve().parents[2]


class _SpecLoader(yaml.SafeLoader):
    """SafeLoader that reads 5e4 as a float, as the scenario files' loader does (PyYAML alone reads a string)."""


_SpecLoader.add_implicit_resolver('tag:yaml.org,2002:float',
                                  re.compile(r'^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
                                  list('-+0123456789'))


class SweepSpecError(ConfigurationError):
    """A SPEC that cannot be expanded into valid cases (unknown parameter, value out of range, zero cases, ...)."""


@dataclass(frozen=True)
class Parameter:
    """A parameter a SPEC sets: the node sections it lives in and the table entries that check its values."""

    name: str
    node: str  # a node name or ALL_NODES
    parameter: str
    specs: tuple  # (node name, ParameterSpec) for each node that declares it

    @property
    def spec(self):
        return self.specs[0][1]

    @property
    def is_list(self) -> bool:
        return isinstance(self.spec.default, list)


@dataclass(frozen=True)
class Axis:
    """One varied parameter (and those that follow it) with its values."""

    parameter: Parameter
    values: tuple
    followers: tuple = ()
    entries: tuple | None = None
    scale: str = 'linear'


@dataclass(frozen=True)
class RandomParameter:
    parameter: Parameter
    distribution: str
    arguments: tuple


@dataclass
class Case:
    """One run: its base scenario, the sections of its parameter file, and what the row records about it."""

    index: int
    scenario: str
    base_path: Path
    sections: list  # [(section key, {dotted name: value})] in file order, the overrides applied
    values: dict  # varied parameter name -> value in this case (the row's parameter columns)
    overrides: dict  # every parameter the SPEC set in this case (name -> value)
    seed: int | None
    draw: int | None
    case_hash: str = ''

    def payload(self, spec: 'SweepSpec') -> dict:
        """What a worker needs to run the case (plain, picklable, JSON-able values)."""
        return {'index': self.index, 'scenario': self.scenario, 'base_folder': str(self.base_path.parent),
                'sections': [[key, dict(flat)] for key, flat in self.sections], 'values': dict(self.values),
                'overrides': dict(self.overrides), 'seed': self.seed, 'draw': self.draw, 'case_hash': self.case_hash,
                'periods': spec.periods, 'run_unstable': spec.run_unstable, 'predict': spec.predict,
                'code_version': code_version()}


@dataclass
class SweepSpec:
    path: Path
    name: str
    description: str
    scenario_paths: list
    fixed: list  # [(Parameter, value)]: the same in every case
    axes: list
    random_parameters: list
    samples: int
    seed: int | None
    periods: int | None
    run_unstable: bool
    predict: bool = True
    cases: list = field(default_factory=list)

    @property
    def varied_names(self) -> list:
        """The row's parameter columns: every varied, follower and random parameter, in SPEC order."""
        names = []
        for axis in self.axes:
            names += [axis.parameter.name] + [follower.name for follower in axis.followers]
        names += [entry.parameter.name for entry in self.random_parameters]
        if len(self.scenario_paths) > 1:
            names = ['scenario'] + names
        return list(dict.fromkeys(names))

    @property
    def dimensions(self) -> list:
        """The swept dimensions with more than one value: [(name, values, scale)] (scenario first if several)."""
        dims = []
        if len(self.scenario_paths) > 1:
            dims.append(('scenario', tuple(path.stem for path in self.scenario_paths), 'category'))
        for axis in self.axes:
            if len(axis.values) > 1:
                scale = axis.scale if all(_is_number(v) for v in axis.values) else 'category'
                dims.append((axis.parameter.name, axis.values, scale))
        return dims


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _fail(path, message):
    raise SweepSpecError(f'{path}: {message}')


def resolve_parameter(name, where) -> Parameter:
    """The Parameter a SPEC name means (``node.parameter`` or ``/**.parameter``), or SweepSpecError."""
    if not isinstance(name, str) or '.' not in name:
        raise SweepSpecError(f"{where}: {name!r} is not a parameter name: write <node>.<parameter> (node one of "
                             f"{', '.join(NODE_NAMES)}) or /**.<parameter>")
    node, _, parameter = name.partition('.')
    if node in (ALL_NODES, '/**'):
        specs = tuple((node_name, spec) for node_name, table in NODE_SPECS.items() for spec in table
                      if spec.name == parameter)
        if not specs:
            known = sorted({spec.name for table in NODE_SPECS.values() for spec in table})
            raise SweepSpecError(f'{where}: no node declares parameter {parameter!r}{_suggest(parameter, known)}')
        return Parameter(name, ALL_NODES, parameter, specs)
    node = node.lstrip('/')
    if node not in NODE_SPECS:
        raise SweepSpecError(f"{where}: unknown node {node!r} in {name!r}; nodes: {', '.join(NODE_NAMES)} or /**")
    table = {spec.name: spec for spec in NODE_SPECS[node]}
    if parameter not in table:
        raise SweepSpecError(f'{where}: unknown parameter {parameter!r} for node {node}'
                             f'{_suggest(parameter, list(table))}')
    return Parameter(name, node, parameter, ((node, table[parameter]),))


def _suggest(word, known) -> str:
    close = difflib.get_close_matches(word, known, n=3)
    return f" (did you mean {', '.join(close)}?)" if close else ''


def check_value(parameter: Parameter, value, where):
    """``value`` coerced to the parameter's type and checked against its range (every declaring node's table).

    An integer is accepted for a floating-point parameter here (a SPEC is not a ROS parameter file)."""
    def coerce(item, default):
        if isinstance(default, float) and isinstance(item, int) and not isinstance(item, bool):
            return float(item)
        return item
    default = parameter.spec.default
    if isinstance(default, list):
        value = [coerce(item, default[0]) for item in value] if isinstance(value, (list, tuple)) else value
    else:
        value = coerce(value, default)
    try:
        for _, spec in parameter.specs:
            value = spec.check(value)
    except ConfigurationError as error:
        raise SweepSpecError(f'{where}: {parameter.name}: {error}') from None
    return value


def _scenario_path(entry, spec_path: Path, where) -> Path:
    from fc_impedance.tools.cli import default_config_dir
    if not isinstance(entry, str) or not entry.strip():
        _fail(spec_path, f'{where}: a scenario is a file name or a path, got {entry!r}')
    candidates = [spec_path.parent / entry, default_config_dir() / entry, default_config_dir() / f'{entry}.yaml']
    if Path(entry).is_absolute():
        candidates = [Path(entry)]
    for candidate in candidates:
        if candidate.is_file():
            return candidate.resolve()
    _fail(spec_path, f'{where}: scenario {entry!r} not found (as a path relative to the SPEC, or a name in '
                     f'{default_config_dir()})')


def _grid_values(parameter, grid, where):
    if not isinstance(grid, dict) or set(grid) - {'start', 'stop', 'num', 'scale'} or \
            not {'start', 'stop', 'num'} <= set(grid):
        raise SweepSpecError(f'{where}: grid needs start, stop, num (and optionally scale: linear or log), got '
                             f'{grid!r}')
    num, scale = grid['num'], grid.get('scale', 'linear')
    if not isinstance(num, int) or isinstance(num, bool) or num < 1:
        raise SweepSpecError(f'{where}: a grid of zero cases: num must be an integer >= 1, got {num!r}')
    if scale not in ('linear', 'log'):
        raise SweepSpecError(f'{where}: grid scale must be linear or log, got {scale!r}')
    start, stop = grid['start'], grid['stop']
    if not (_is_number(start) and _is_number(stop)):
        raise SweepSpecError(f'{where}: grid start and stop must be numbers, got {start!r}, {stop!r}')
    if scale == 'log' and (start <= 0 or stop <= 0):
        raise SweepSpecError(f'{where}: a log grid needs start and stop > 0, got {start!r}, {stop!r}')
    points = np.geomspace(start, stop, num) if scale == 'log' else np.linspace(start, stop, num)
    if isinstance(parameter.spec.default, int) and not isinstance(parameter.spec.default, bool):
        return tuple(dict.fromkeys(int(round(p)) for p in points)), scale
    return tuple(float(p) for p in points), scale


def _axis(parameter, body, where) -> Axis:
    if not isinstance(body, dict):
        raise SweepSpecError(f'{where}: give values: [...] or grid: {{start, stop, num}}, got {body!r}')
    unknown = set(body) - {'values', 'grid', 'also', 'entries'}
    if unknown:
        raise SweepSpecError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; known: values, grid, also, "
                             'entries')
    if ('values' in body) == ('grid' in body):
        raise SweepSpecError(f'{where}: give exactly one of values or grid')
    scale = 'linear'
    if 'values' in body:
        values = body['values']
        if not isinstance(values, list):
            raise SweepSpecError(f'{where}: values must be a list, got {values!r}')
        if not values:
            raise SweepSpecError(f'{where}: a grid of zero cases: values is empty')
        values = tuple(values)
    else:
        values, scale = _grid_values(parameter, body['grid'], where)
    entries = body.get('entries')
    if entries is not None:
        if not parameter.is_list:
            raise SweepSpecError(f'{where}: entries applies to list parameters; {parameter.name} is a '
                                 f'{parameter.spec.type_name}')
        if not isinstance(entries, list) or not entries or not all(
                isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in entries):
            raise SweepSpecError(f'{where}: entries must be a non-empty list of indices >= 0, got {entries!r}')
        entries = tuple(entries)
    also = body.get('also', [])
    if not isinstance(also, list):
        raise SweepSpecError(f'{where}: also must be a list of parameter names, got {also!r}')
    followers = tuple(resolve_parameter(name, f'{where}: also') for name in also)
    return Axis(parameter, values, followers, entries, scale)


def _random_parameter(parameter, body, where) -> RandomParameter:
    if not isinstance(body, dict) or len(body) != 1 or next(iter(body)) not in DISTRIBUTIONS:
        raise SweepSpecError(f"{where}: give one distribution ({', '.join(DISTRIBUTIONS)}) with its arguments, got "
                             f'{body!r}')
    distribution, arguments = next(iter(body.items()))
    if not isinstance(arguments, list) or not arguments:
        raise SweepSpecError(f'{where}: {distribution} needs a list of arguments, got {arguments!r}')
    if distribution != 'choice':
        if len(arguments) != 2 or not all(_is_number(a) for a in arguments):
            raise SweepSpecError(f'{where}: {distribution} needs two numbers, got {arguments!r}')
        low, high = arguments
        if distribution in ('uniform', 'loguniform') and not low < high:
            raise SweepSpecError(f'{where}: {distribution} needs low < high, got {arguments!r}')
        if distribution == 'loguniform' and low <= 0:
            raise SweepSpecError(f'{where}: loguniform needs low > 0, got {arguments!r}')
        if distribution == 'normal' and not high > 0:
            raise SweepSpecError(f'{where}: normal needs a standard deviation > 0, got {arguments!r}')
        if parameter.spec.type_name not in ('float', 'float[]'):
            raise SweepSpecError(f'{where}: {distribution} draws floats; {parameter.name} is a '
                                 f'{parameter.spec.type_name} (use choice)')
    return RandomParameter(parameter, distribution, tuple(arguments))


def _draw(entry: RandomParameter, rng):
    low, *rest = entry.arguments
    if entry.distribution == 'uniform':
        return float(rng.uniform(low, rest[0]))
    if entry.distribution == 'loguniform':
        return float(math.exp(rng.uniform(math.log(low), math.log(rest[0]))))
    if entry.distribution == 'normal':
        return float(rng.normal(low, rest[0]))
    return entry.arguments[int(rng.integers(len(entry.arguments)))]


def load_sweep_spec(path) -> SweepSpec:
    """Read, check and expand a SPEC; every case is validated against the nodes' tables (SweepSpecError)."""
    path = Path(path)
    document = read_yaml_file(path, _SpecLoader, 'SPEC', SweepSpecError)
    if not isinstance(document, dict):
        _fail(path, f"a SPEC is a mapping with keys {', '.join(SPEC_KEYS)}")
    unknown = sorted(set(document) - set(SPEC_KEYS))
    if unknown:
        _fail(path, f"unknown key(s) {', '.join(map(str, unknown))}; known: {', '.join(SPEC_KEYS)}")
    scenarios = document.get('scenarios')
    if isinstance(scenarios, str):
        scenarios = [scenarios]
    if not isinstance(scenarios, list) or not scenarios:
        _fail(path, 'scenarios: name one base scenario file or more (a list)')
    scenario_paths = [_scenario_path(entry, path, f'scenarios[{i}]') for i, entry in enumerate(scenarios)]
    if len({p.stem for p in scenario_paths}) != len(scenario_paths):
        _fail(path, 'scenarios: two base scenarios have the same file name')

    fixed = [(resolve_parameter(name, f'{path}: set'), value) for name, value in _mapping(document, 'set',
                                                                                          path).items()]
    axes = [_axis(resolve_parameter(name, f'{path}: vary'), body, f'{path}: vary {name}')
            for name, body in _mapping(document, 'vary', path).items()]

    random_body = document.get('random')
    random_parameters, samples, seed = [], 1, None
    if random_body is not None:
        if not isinstance(random_body, dict) or set(random_body) - {'samples', 'seed', 'parameters'}:
            _fail(path, 'random: give samples, seed and parameters')
        samples, seed = random_body.get('samples'), random_body.get('seed', 0)
        if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
            _fail(path, f'random: a grid of zero cases: samples must be an integer >= 1, got {samples!r}')
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            _fail(path, f'random: seed must be an integer >= 0, got {seed!r}')
        random_parameters = [_random_parameter(resolve_parameter(name, f'{path}: random'), body,
                                               f'{path}: random {name}')
                             for name, body in _mapping(random_body, 'parameters', path).items()]
        if not random_parameters:
            _fail(path, 'random: parameters is empty')

    names = [p.name for p, _ in fixed] + [a.parameter.name for a in axes] + \
        [f.name for a in axes for f in a.followers] + [r.parameter.name for r in random_parameters]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        _fail(path, f"parameter(s) set more than once: {', '.join(repeated)}")

    periods = document.get('periods')
    if periods is not None:
        if not isinstance(periods, int) or isinstance(periods, bool) or periods < 1:
            _fail(path, f'periods must be an integer >= 1, got {periods!r}')
        if any(name.endswith('.duration_s') for name in names):
            _fail(path, 'periods sets simulator.duration_s (periods x the reference period): do not set both')
    run_unstable = document.get('run_unstable', False)
    if not isinstance(run_unstable, bool):
        _fail(path, f'run_unstable must be true or false, got {run_unstable!r}')
    predict = document.get('predict', True)
    if not isinstance(predict, bool):
        _fail(path, f'predict must be true or false, got {predict!r}')
    name = document.get('name', path.stem)
    spec = SweepSpec(path.resolve(), str(name), str(document.get('description', '')), scenario_paths, fixed, axes,
                     random_parameters, samples, seed, periods, run_unstable, predict)
    spec.cases = expand_cases(spec)
    return spec


def _mapping(document, key, path) -> dict:
    value = document.get(key) or {}
    if not isinstance(value, dict):
        _fail(path, f'{key} must map parameter names to values, got {value!r}')
    return value


def expand_cases(spec: SweepSpec) -> list:
    """Every case of the SPEC (scenarios x axes x draws), each checked against the nodes' tables."""
    bases = {}
    for base in spec.scenario_paths:
        try:
            bases[base] = load_parameter_file(base)
        except ConfigurationError as error:
            raise SweepSpecError(f'{spec.path}: base scenario: {error}') from None
    draws = list(range(spec.samples)) if spec.random_parameters else [None]
    cases = []
    for base, *point, draw in itertools.product(spec.scenario_paths, *[axis.values for axis in spec.axes], draws):
        index = len(cases)
        case = Case(index, base.stem, base, [[key, dict(flat)] for key, flat in bases[base].sections], {}, {},
                    spec.seed if draw is not None else None, draw)
        if len(spec.scenario_paths) > 1:
            case.values['scenario'] = base.stem
        assigned = [(parameter, value, None) for parameter, value in spec.fixed]
        for axis, value in zip(spec.axes, point, strict=True):
            assigned += [(parameter, value, axis.entries) for parameter in (axis.parameter, *axis.followers)]
        if draw is not None:
            rng = np.random.default_rng([spec.seed, draw])
            assigned += [(entry.parameter, _draw(entry, rng), None) for entry in spec.random_parameters]
        described = ', '.join(f'{parameter.name}={value!r}' for parameter, value, _ in assigned[len(spec.fixed):])
        where = f"{spec.path}: case {index} ({base.stem}{', ' + described if described else ''})"
        for parameter, value, entries in assigned:
            case.overrides[parameter.name] = _apply(case, parameter, value, entries, where)
        for parameter, value, _ in assigned[len(spec.fixed):]:
            case.values[parameter.name] = value
        if spec.periods is not None:
            period = _resolved(case, 'trajectory', where)['period_s']
            duration = resolve_parameter('simulator.duration_s', where)
            case.overrides[duration.name] = _apply(case, duration, spec.periods * period, None, where)
        resolved = {node: _resolved(case, node, where) for node in NODE_NAMES}
        if resolved['simulator']['control_rate_hz'] != resolved['impedance_controller']['control_rate_hz']:
            raise SweepSpecError(f'{where}: control_rate_hz differs between simulator and impedance_controller: vary '
                                 '/**.control_rate_hz (every node) or both')
        case.case_hash = case_hash(base.stem, resolved, spec)
        cases.append(case)
    if not cases:
        _fail(spec.path, 'a grid of zero cases')
    return cases


def _apply(case: Case, parameter: Parameter, value, entries, where):
    """Set ``parameter`` to ``value`` in the case's sections (a scalar into a list parameter fills its entries)."""
    if parameter.is_list and not isinstance(value, list):
        current = list(_current_value(case, parameter))
        indices = entries if entries is not None else range(len(current))
        if max(indices) >= len(current):
            raise SweepSpecError(f'{where}: {parameter.name} has {len(current)} entries, entries names '
                                 f'{max(indices)}')
        for i in indices:
            current[i] = value
        value = current
    value = check_value(parameter, value, where)
    if parameter.node == ALL_NODES:
        for key, flat in case.sections:
            if key not in ('**', '*'):
                flat.pop(parameter.parameter, None)  # a node's own section would beat /**
        section = next((flat for key, flat in case.sections if key == '**'), None)
        if section is None:
            section = {}
            case.sections.insert(0, ['**', section])
    else:
        section = next((flat for key, flat in reversed(case.sections) if key.split('/')[-1] == parameter.node),
                       None)
        if section is None:
            section = {}
            case.sections.append([parameter.node, section])
    section[parameter.parameter] = value
    return value


def _current_value(case: Case, parameter: Parameter):
    """The value a node receives before the SPEC's (its own section's, /**'s, or the table's default), found the
    way ParameterFile.values_for finds it; the check happens when the case is resolved."""
    node = parameter.specs[0][0]
    value = parameter.spec.default
    for key, flat in case.sections:
        if (key in ('**', '*') or key.split('/')[-1] == node) and parameter.parameter in flat:
            value = flat[parameter.parameter]
    return value if isinstance(value, list) else [value]


def _resolved(case: Case, node: str, where) -> dict:
    parameter_file = ParameterFile(case.base_path, tuple((key, flat) for key, flat in case.sections))
    values, own = parameter_file.values_for(node)
    try:
        return resolve_parameters(NODE_SPECS[node], values, node, checked_names=own)
    except ConfigurationError as error:
        raise SweepSpecError(f'{where}: {str(error).splitlines()[0]}') from None


def case_hash(scenario: str, resolved: dict, spec: SweepSpec) -> str:
    """The resume key: every resolved parameter of the three nodes, what the row measures, and the code version."""
    document = {'scenario': scenario, 'parameters': resolved, 'periods': spec.periods,
                'run_unstable': spec.run_unstable, 'predict': spec.predict, 'code': code_version()}
    text = json.dumps(document, sort_keys=True, default=repr, separators=(',', ':'))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


_CODE_VERSION = None


def code_version() -> str:
    """``fc_impedance+<hash>``: a hash of the sources that decide a case's numbers (the same on every machine that
    runs the same code, whether or not it is a git checkout)."""
    global _CODE_VERSION
    if _CODE_VERSION is None:
        digest = hashlib.sha256()
        files = sorted({*[p for folder in CODE_FOLDERS for p in (SOURCE_ROOT / folder).glob('*.py')],
                        *[SOURCE_ROOT / name for name in CODE_FILES]})
        for file in files:
            digest.update(file.relative_to(SOURCE_ROOT).as_posix().encode() + b'\0')
            digest.update(file.read_bytes() + b'\0')
        _CODE_VERSION = f'fc_impedance+{digest.hexdigest()[:12]}'
    return _CODE_VERSION


def case_document(sections) -> dict:
    """A ROS 2 parameter file's document from sections (dotted names nested again)."""
    document = {}
    for key, flat in sections:
        nested = {}
        for name, value in flat.items():
            *parents, leaf = name.split('.')
            node = nested
            for part in parents:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):  # a leaf that is also a prefix: keep the dotted name flat
                    node = None
                    break
            if node is None:
                nested[name] = value
            else:
                node[leaf] = value
        document['/**' if key == '**' else key] = {'ros__parameters': nested}
    return document
