"""Parameters of the nodes, defined once: the ROS nodes declare them from these tables, the offline runner reads the
same YAML files through them, and the README's parameter reference is generated from them.

A scenario file is a ROS 2 parameter file: ``node_name: {ros__parameters: {...}}`` (nested keys become dotted
names, ``/**`` applies to every node, sections apply in file order as in rclpy). ``load_parameter_file`` reads
one and ``resolve_parameters`` checks a node's values against its table (unknown names, wrong types and
out-of-range values are errors) and fills in defaults.
"""

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from fc_impedance.core.adaptation import GateSettings
from fc_impedance.core.arm import ArmParameters, TwoLinkArm
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.laws import (
    FEEDFORWARDS,
    MODES,
    AdaptiveLaw,
    AdaptiveRobustness,
    ForceCancelLaw,
    FourierBasis,
    HoganLaw,
    SingularityDamping,
    check_mode,
)
from fc_impedance.core.reference import make_reference
from fc_impedance.core.safety import EffortLimiter

PAPER_LYAPUNOV_Q = [20000.0, 0.0, 3000.0, 0.0,
                    0.0, 140000.0, 0.0, 1200.0,
                    3000.0, 0.0, 600.0, 0.0,
                    0.0, 1200.0, 0.0, 300.0]


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter: its default fixes the type (bool, int, float, str or a list of one of them)."""

    name: str
    default: object
    description: str
    minimum: float | None = None
    maximum: float | None = None
    read_only: bool = False
    choices: tuple = field(default=())

    @property
    def type_name(self) -> str:
        if isinstance(self.default, list):
            return f'{type(self.default[0]).__name__}[]'
        return type(self.default).__name__

    def check(self, value):
        """Return ``value`` coerced to the declared type, or raise ConfigurationError saying what is wrong."""
        expected = self.default
        if isinstance(expected, list):
            if not isinstance(value, (list, tuple)) or not value:
                raise ConfigurationError(f'parameter {self.name} must be a non-empty list of '
                                         f'{type(expected[0]).__name__}, got {value!r}')
            return [self._check_scalar(v, expected[0]) for v in value]
        return self._check_scalar(value, expected)

    def _check_scalar(self, value, expected):
        if isinstance(expected, bool):
            if not isinstance(value, bool):
                raise ConfigurationError(f'parameter {self.name} must be true or false, got {value!r}')
            return value
        if isinstance(expected, str):
            if not isinstance(value, str):
                raise ConfigurationError(f'parameter {self.name} must be a string, got {value!r}')
            if self.choices and value not in self.choices:
                raise ConfigurationError(f"parameter {self.name} must be one of {', '.join(self.choices)}; "
                                         f'got {value!r}')
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigurationError(f'parameter {self.name} must be a number, got {value!r}')
        if isinstance(expected, int) and not isinstance(value, int):
            raise ConfigurationError(f'parameter {self.name} must be an integer, got {value!r}')
        if isinstance(expected, float) and not isinstance(value, float):
            # rclpy refuses an INTEGER for a DOUBLE parameter; refuse it here too, so files behave the same offline.
            raise ConfigurationError(f'parameter {self.name} is a floating-point number: write {value}.0, '
                                     f'got the integer {value!r}')
        number = int(value) if isinstance(expected, int) else float(value)
        if not math.isfinite(number):
            raise ConfigurationError(f'parameter {self.name} must be finite, got {value!r}')
        if self.minimum is not None and number < self.minimum:
            raise ConfigurationError(f'parameter {self.name} must be >= {self.minimum:g}, got {value!r}')
        if self.maximum is not None and number > self.maximum:
            raise ConfigurationError(f'parameter {self.name} must be <= {self.maximum:g}, got {value!r}')
        return number


def arm_parameter_specs(prefix: str, whose: str) -> list:
    defaults = ArmParameters()
    return [
        ParameterSpec(f'{prefix}.link_masses', list(defaults.link_masses), f'{whose} link masses m1, m2 (kg)',
                      read_only=True),
        ParameterSpec(f'{prefix}.link_lengths', list(defaults.link_lengths), f'{whose} link lengths l1, l2 (m)',
                      read_only=True),
        ParameterSpec(f'{prefix}.com_distances', list(defaults.com_distances),
                      f'{whose} joint-to-centre-of-mass distances lc1, lc2 (m)', read_only=True),
        ParameterSpec(f'{prefix}.link_inertias', list(defaults.link_inertias),
                      f'{whose} link moments of inertia about the centre of mass I1, I2 (kg m^2)', read_only=True),
        ParameterSpec(f'{prefix}.gravity', defaults.gravity, f'{whose} gravity along -y (m/s^2)', 0.0, 100.0,
                      read_only=True),
    ]


JOINT_NAMES_SPEC = ParameterSpec('joint_names', ['joint1', 'joint2'],
                                 'joint names, in the order of the effort command (JointState is read by name)',
                                 read_only=True)
#: ros2_control's name for the same list (JointGroupEffortController's ``joints``): a file written for a
#: controller_manager setup works as it is. [''] (the default) leaves ``joint_names`` in charge.
JOINTS_ALIAS_SPEC = ParameterSpec('joints', [''], "the joints by ros2_control's name (JointGroupEffortController's "
                                  "joints): when set, the joint_names list; [''] (default): joint_names",
                                  read_only=True)


def apply_joints_alias(params: dict) -> dict:
    """``joint_names`` from ``joints`` when that is set (both set and different: ConfigurationError). In place."""
    joints = params.get('joints', [''])
    if joints == ['']:
        return params
    if any(not name for name in joints) or len(set(joints)) != len(joints):
        raise ConfigurationError(f'parameter joints must name distinct joints, got {joints!r}')
    names = params.get('joint_names')
    if names not in (None, JOINT_NAMES_SPEC.default, joints):
        raise ConfigurationError(f'parameters joints {joints!r} and joint_names {names!r} differ: set one of them')
    params['joint_names'] = list(joints)
    return params
def robot_parameter_specs(whose: str) -> list:
    """The arm as a URDF (issue 9): empty robot_description and robot_description_file select the paper's closed-form
    2-link arm (the ``model.*`` / ``arm.*`` parameters), the reference and fast path."""
    return [
        ParameterSpec('robot_description', '', f'{whose} URDF text (as ros2_control and robot_state_publisher take '
                      "it); empty: robot_description_file, or the paper's closed-form arm if that is empty too",
                      read_only=True),
        ParameterSpec('robot_description_file', '', f'{whose} URDF file: package://pkg/path, an absolute path or one '
                      'relative to the scenario file or this package', read_only=True),
        ParameterSpec('base_frame', 'base_link', 'URDF frame the task coordinates (and the wall) are expressed in; '
                      "fixed to the URDF's root", read_only=True),
        ParameterSpec('tool_frame', 'tool0', 'URDF frame whose origin the impedance acts on', read_only=True),
        ParameterSpec('locked_joints', ['*:0.0'], 'movable URDF joints not in joint_names, held at a position: '
                      "entries 'name:position' (rad or m); '*' stands for every other one", read_only=True),
    ]


CONTROL_RATE_SPEC = ParameterSpec('control_rate_hz', 1000.0, 'control rate (Hz): one command per period',
                                  1.0, 100000.0, read_only=True)

#: Real-time scheduling of a node's loop, as ros2_control's controller_manager offers it (its thread_priority,
#: cpu affinity); shared by the simulator and the controller. Applied at start-up to the process's main thread.
REALTIME_SCHEDULING_SPECS = [
    ParameterSpec('realtime.sched_priority', 0, 'run the loop SCHED_FIFO at this priority (1-99); 0 leaves the '
                  'default scheduler. A refusal by the OS (no CAP_SYS_NICE / rtprio limit) is a warning', 0, 99,
                  read_only=True),
    ParameterSpec('realtime.cpu', -1, 'pin the loop to this CPU (os.sched_setaffinity); -1 does not pin', -1, 4095,
                  read_only=True),
]

CONTROLLER_SPECS = [
    ParameterSpec('mode', 'hogan', 'control law: hogan (eq. 10, needs /wall/wrench), force_cancel (eq. 12) or '
                  'adaptive (eq. 14/19); switchable at runtime', choices=MODES),
    CONTROL_RATE_SPEC,
    JOINT_NAMES_SPEC,
    JOINTS_ALIAS_SPEC,
    ParameterSpec('impedance.inertia', [0.15, 0.15], 'target inertia M, diagonal (kg)'),
    ParameterSpec('impedance.damping', [100.0, 100.0], 'target damping B, diagonal (N s/m)'),
    ParameterSpec('impedance.stiffness', [3000.0, 3000.0], 'target stiffness K, diagonal (N/m)'),
    *arm_parameter_specs('model', "controller's model of the arm:"),
    *robot_parameter_specs("controller's model of the arm:"),
    ParameterSpec('robot_description_topic', False, 'take the URDF from /robot_description (transient local, as '
                  'robot_state_publisher publishes it) at start, in place of robot_description', read_only=True),
    ParameterSpec('robot_description_timeout_s', 30.0, 'robot_description_topic: wall seconds to wait for the '
                  'message before exiting with the reason', 0.1, 1e6, read_only=True),
    ParameterSpec('task', 'planar_xy', 'task coordinates: planar_xy (the paper: x-y of the tool in the base frame), '
                  'position (3-D translation) or pose (translation and rotation vector)',
                  choices=('planar_xy', 'position', 'pose'), read_only=True),
    ParameterSpec('nullspace.stiffness', 10.0, 'arms with more joints than task coordinates: posture stiffness in the '
                  'null space of the task (N m/rad)', 0.0, 1e6),
    ParameterSpec('nullspace.damping', 2.0, 'null-space posture damping (N m s/rad)', 0.0, 1e6),
    ParameterSpec('nullspace.posture', [0.0], 'null-space posture (rad, one per joint); [0.0] alone with more '
                  'joints: the first joint state of the episode', read_only=True),
    ParameterSpec('adaptive.gamma', 0.1, 'adaptation weighting Gamma = gamma I (larger is slower)', 1e-9, 1e9),
    ParameterSpec('adaptive.lyapunov_q', list(PAPER_LYAPUNOV_Q),
                  'Q of A_e^T P + P A_e = -Q for x_e = [e; e\']: (2k)x(2k) row-major, or 3 values per task axis '
                  '(position, cross, rate weights; k axes); paper: 4x4 for [ex, ey, ex\', ey\'] (left at the '
                  "paper's on another task: its x-axis weights 20000, 3000, 600 on every axis)"),
    ParameterSpec('adaptive.basis_terms', 21, 'Fourier basis size beta (odd: constant + sin/cos pairs)', 1, 401,
                  read_only=True),
    ParameterSpec('adaptive.basis_period_s', 10.0, 'Fourier basis fundamental period (s); paper: not stated, '
                  'taken as the reference period', 1e-3, 1e6, read_only=True),
    ParameterSpec('adaptive.basis_constant', 0.1, 'value of the constant basis term; 0.1 makes the paper\'s '
                  'h(0) = [-3, 5] agree with w(0) = [-30, ...], [50, ...]', 1e-9, 1e9, read_only=True),
    ParameterSpec('adaptive.initial_weights_x', [-30.0], 'leading entries of w1(0); the rest are 0 (paper: '
                  '[-30 ... 0])', read_only=True),
    ParameterSpec('adaptive.initial_weights_y', [50.0], 'leading entries of w2(0); the rest are 0 (paper: '
                  '[50 ... 0])', read_only=True),
    *[ParameterSpec(f'adaptive.initial_weights_{axis}', [0.0], f'leading entries of the weight column of task '
                    f'axis {axis} (task position or pose); the rest are 0', read_only=True)
      for axis in ('z', 'rx', 'ry', 'rz')],
    ParameterSpec('adaptive.robustness', 'none', 'remedy for weight drift: none (the paper\'s law), sigma '
                  '(switching sigma-modification) or projection (onto |w_i| <= weight_bound)',
                  choices=('none', 'sigma', 'projection')),
    ParameterSpec('adaptive.weight_bound', 200.0, 'weight-norm bound per axis for sigma/projection', 1e-6, 1e9),
    ParameterSpec('adaptive.sigma', 1.0, 'largest leakage rate of the sigma-modification (1/s)', 1e-9, 1e6),
    # The contact gate (core/adaptation.py); defaults: the paper's arm (free space |K e + B e'| < 11 N, contact 100+ N)
    ParameterSpec('adaptive.contact_force_n', 15.0, "no adaptation while |K e + B e'| (translation rows, N; about the "
                  'contact force in contact) exceeds this: set it between the free-space and the contact values; 0: '
                  'never (the paper)', 0.0, 1e6, read_only=True),
    ParameterSpec('adaptive.contact_hold_s', 0.2, 'no adaptation either for this long after a contact (s): the '
                  'recovery from the wall', 0.0, 1e3, read_only=True),
    ParameterSpec('adaptive.contact_lookback_s', 0.1, 'on entering contact, the weights go back to those of this long '
                  'before (s)', 0.0, 10.0, read_only=True),
    ParameterSpec('adaptive.leak_rate', 0.01, 'while adapting, the weights relax to their initial values at this rate '
                  '(1/s); 0: no leak (the paper)', 0.0, 100.0, read_only=True),
    ParameterSpec('adaptive.feedforward', 'none', "none (the paper) or gravity: g(q) of the controller's model added, "
                  'h^ learns the rest', choices=FEEDFORWARDS, read_only=True),
    ParameterSpec('singularity.threshold', 0.02, 'manipulability |det J| (m^2) below which the damped '
                  'least-squares inverse replaces J^-1', 1e-9, 10.0),
    ParameterSpec('singularity.max_damping', 0.05, 'damping lambda (m) of the damped inverse at det J = 0',
                  1e-9, 10.0),
    ParameterSpec('effort_limits', [1000.0, 1000.0], 'per-joint |effort| limit (N m); commands are clipped'),
    ParameterSpec('max_effort_rate', 0.0, 'largest effort change per second (N m/s); 0 disables', 0.0, 1e9),
    ParameterSpec('stability.contact_stiffness', 5.0e4, 'environment stiffness assumed by the sampled-stability '
                  'check (N/m); 0 checks free space only', 0.0, 1e9),
    ParameterSpec('stability.min_decay_rate', 1.0, 'margin of the sampled-stability check: slowest sampled mode '
                  'must decay at least this fast (1/s)', 0.0, 1e6),
    # Fault tolerance (issue 5): what the controller does with bad, stale or late inputs.
    ParameterSpec('state_timeout_s', 0.5, 'no valid joint state for this long (wall s): the controller stops '
                  'commanding and reports stale until states return; 0 disables', 0.0, 1e6),
    ParameterSpec('joint_states.max_lead_s', 0.01, 'a joint state stamped further ahead of the clock than this (s; '
                  'at least 2 control periods) is rejected as a stamp jump', 0.0, 1e6),
    ParameterSpec('joint_states.allow_extra_joints', True, 'accept joint states that name joints besides '
                  'joint_names (a shared /joint_states; else they are rejected as unknown names). A state with none '
                  'of joint_names is ignored (counted), one with only some of them is rejected'),
    ParameterSpec('joint_states.second_source', 'fault', 'a second publisher of joint_names on the state topic '
                  '(on sim time: a stamp off the control-rate grid, or a second, different state for a stamp '
                  'already answered): fault (safe state, ERROR; a real arm: the loop may have acted on it) or '
                  'ignore (not used, counted, WARN; lockstep reproductions)', choices=('fault', 'ignore')),
    ParameterSpec('latency.check', True, 'compare the age of each joint state (clock - stamp) with the delay the '
                  'gains tolerate (sampled-stability check with delay) and go to the safe state beyond it'),
    ParameterSpec('latency.window_steps', 20, 'the delay is judged by the mean age of this many last states, '
                  'against the delay the gains tolerate (the stability analysis models a sustained delay; one late '
                  'state is jitter); 1 judges every state alone', 1, 100_000),
    ParameterSpec('latency.max_age_s', 0.02, 'one state older than this (s) goes to the safe state at once (a '
                  'broken loop, not jitter); 0 disables', 0.0, 1e6),
    ParameterSpec('latency.recover_steps', 0, 'leave the latency safe state after this many consecutive states '
                  'young enough; 0: stay until the ~/reset_fault service is called', 0, 1_000_000_000),
    ParameterSpec('safe_state', 'hold', 'command in the safe state: hold (gravity of the model minus joint '
                  'damping) or zero (no effort)', choices=('hold', 'zero')),
    ParameterSpec('safe_state_damping', 2.0, 'joint damping of the hold safe state (N m s/rad)', 0.0, 1e6),
    ParameterSpec('wrench.timeout_s', 0.05, 'hogan: a step waits this long (wall s) for the wrench with its stamp '
                  'before the sensor counts as failed', 1e-4, 1e3),
    ParameterSpec('wrench.fallback', 'force_cancel', 'hogan with a failed force sensor (wrench missing or non-finite): '
                  'force_cancel (the same law without the force term) or none (stop commanding)',
                  choices=('force_cancel', 'none')),
    ParameterSpec('wrench.recover', False, 'return from the fallback to hogan once valid wrenches arrive again '
                  '(else the fallback holds until ~/reset_fault or a change of mode)'),
    ParameterSpec('wrench_estimate.cutoff_hz', 50.0, 'low-pass cutoff of the sensorless wrench estimate published '
                  'on ~/wrench_estimate (Hz, below half the control rate)', 1e-3, 1e6),
    *REALTIME_SCHEDULING_SPECS,
]

TRAJECTORY_SPECS = [
    CONTROL_RATE_SPEC,  # publication rate on the wall clock when not on sim time
    ParameterSpec('kind', 'circle', 'reference shape: circle or fixed_point', choices=('circle', 'fixed_point')),
    ParameterSpec('center', [0.8, 1.0], 'circle centre (m, base frame; 2 values: the x-y plane, 3: 3-D), or the point '
                  'held by fixed_point'),
    ParameterSpec('normal', [0.0, 0.0, 1.0], "normal of the circle's plane (3-D): the circle is centre + r (sin th u - "
                  'cos th w), u = base x projected onto the plane, w = normal x u, th = 2 pi t / period + start_phase'),
    ParameterSpec('orientation_rpy', [0.0, 0.0, 0.0], 'tool orientation to hold (roll, pitch, yaw in the base '
                  'frame, rad; task pose only)'),
    ParameterSpec('base_frame', 'base_link', 'frame of a 3-D reference (header.frame_id); a 2-value centre keeps the '
                  "paper's plane message", read_only=True),
    ParameterSpec('radius', 0.2, 'circle radius (m)', 1e-6, 100.0),
    ParameterSpec('period_s', 10.0, 'time for one lap (s)', 1e-3, 1e6),
    ParameterSpec('start_phase', 0.0, 'phase at t = 0 (rad); 0 starts at the bottom, centre - [0, radius]',
                  -100.0, 100.0),
    ParameterSpec('lookahead_steps', 1, 'on sim time, the sample published on /clock t_k is the one for t_k + n '
                  'periods (and those before it that no earlier tick covered): the reference is at the controller '
                  'before the state it goes with, and the trajectory node is off the state -> command path',
                  1, 10, read_only=True),
    *REALTIME_SCHEDULING_SPECS,
]


class _RosYamlLoader(yaml.SafeLoader):
    """SafeLoader that reads 5e4 as a float, as the ROS parameter parser does (PyYAML's YAML 1.1 needs a dot)."""


_RosYamlLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
    list('-+0123456789'))

WILDCARDS = ('**', '*')


@dataclass(frozen=True)
class ParameterFile:
    """A ROS 2 parameter file: its sections in file order, each (node key without leading '/', flat params)."""

    path: Path
    sections: tuple

    def node_names(self) -> list:
        """Names of the nodes the file has sections for (wildcards excluded), in file order."""
        names = [key.split('/')[-1] for key, _ in self.sections if key not in WILDCARDS]
        return list(dict.fromkeys(names))

    def values_for(self, node_name: str):
        """(values, own_names): what node ``node_name`` receives, sections applied in file order as rclpy does,
        and the names that came from its own section (the rest came from ``/**``)."""
        values, own = {}, set()
        for key, flat in self.sections:
            if key in WILDCARDS:
                values.update(flat)
            elif key.split('/')[-1] == node_name:
                values.update(flat)
                own.update(flat)
        return values, own


def load_parameter_file(path) -> ParameterFile:
    """Read a ROS 2 parameter YAML file (``node: {ros__parameters: {...}}``, nested keys become dotted names)."""
    path = Path(path)
    try:
        document = yaml.load(path.read_text(), Loader=_RosYamlLoader)  # noqa: S506 (a SafeLoader subclass)
    except OSError as error:
        raise ConfigurationError(f'cannot read parameter file {path}: {error.strerror}') from None
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise ConfigurationError(f'{path} is not valid YAML{where}: {getattr(error, "problem", error)}') from None
    if not isinstance(document, dict):
        raise ConfigurationError(f'{path} must map node names to {{ros__parameters: ...}}, '
                                 f'got {type(document).__name__}')
    sections = []
    for node_name, body in document.items():
        if not isinstance(body, dict) or set(body) != {'ros__parameters'} or not isinstance(body['ros__parameters'],
                                                                                            dict):
            raise ConfigurationError(f'{path}: entry {node_name!r} must hold exactly one key ros__parameters with '
                                     'a mapping of parameters')
        sections.append((str(node_name).strip('/'), _flatten(body['ros__parameters'])))
    return ParameterFile(path, tuple(sections))


def _flatten(mapping, prefix=''):
    flat = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(_flatten(value, f'{name}.'))
        else:
            flat[name] = value
    return flat


#: Parameters every rclpy node has; accepted in files but not part of the tables.
ROS_BUILTIN_PARAMETERS = ('use_sim_time',)


def resolve_parameters(specs, values: dict, node_name: str, checked_names=None) -> dict:
    """Check ``values`` against ``specs``; return every declared parameter (defaults filled in).

    A name the node does not declare is an error (most likely a typo) if it is in ``checked_names`` (default: all
    of ``values``) and ignored otherwise: values from ``/**`` apply only where a node declares them, as in ROS.
    """
    by_name = {spec.name: spec for spec in specs}
    checked = set(values) if checked_names is None else set(checked_names)
    values = {name: value for name, value in values.items() if name in by_name or name in checked}
    unknown = sorted(set(values) - set(by_name) - set(ROS_BUILTIN_PARAMETERS))
    if unknown:
        raise ConfigurationError(f"unknown parameter(s) for node {node_name}: {', '.join(unknown)}; known: "
                                 f"{', '.join(sorted(by_name))}")
    resolved = {}
    for spec in specs:
        resolved[spec.name] = spec.check(values[spec.name]) if spec.name in values else spec.default
    return apply_joints_alias(resolved)


def arm_from_parameters(params: dict, prefix: str) -> TwoLinkArm:
    return TwoLinkArm(ArmParameters(
        link_masses=tuple(params[f'{prefix}.link_masses']),
        link_lengths=tuple(params[f'{prefix}.link_lengths']),
        com_distances=tuple(params[f'{prefix}.com_distances']),
        link_inertias=tuple(params[f'{prefix}.link_inertias']),
        gravity=params[f'{prefix}.gravity']))


def impedance_from_parameters(params: dict) -> TargetImpedance:
    return TargetImpedance(_diagonal(params, 'impedance.inertia'), _diagonal(params, 'impedance.damping'),
                           _diagonal(params, 'impedance.stiffness'))


def _diagonal(params, name):
    value = params[name]
    if len(value) != 2:
        raise ConfigurationError(f'parameter {name} is the diagonal of a 2x2 matrix: give 2 values, got {value!r}')
    return np.asarray(value, dtype=float)


def initial_weights_from_parameters(params: dict) -> np.ndarray:
    terms = params['adaptive.basis_terms']
    weights = np.zeros((terms, 2))
    for column, name in enumerate(('adaptive.initial_weights_x', 'adaptive.initial_weights_y')):
        leading = params[name]
        if len(leading) > terms:
            raise ConfigurationError(f'parameter {name} has {len(leading)} entries but the basis has only {terms}')
        weights[:len(leading), column] = leading
    return weights


def lyapunov_q_from_parameters(params: dict) -> np.ndarray:
    values = params['adaptive.lyapunov_q']
    if len(values) != 16:
        raise ConfigurationError(f'parameter adaptive.lyapunov_q is a 4x4 matrix row-major: give 16 values, '
                                 f'got {len(values)}')
    return np.asarray(values, dtype=float).reshape(4, 4)


def law_from_parameters(params: dict, mode: str | None = None, arm: TwoLinkArm | None = None):
    """Build the control law named by ``mode`` (default: the ``mode`` parameter) from controller parameters."""
    mode = check_mode(params['mode'] if mode is None else mode)
    arm = arm_from_parameters(params, 'model') if arm is None else arm
    impedance = impedance_from_parameters(params)
    singularity = SingularityDamping(params['singularity.threshold'], params['singularity.max_damping'])
    if mode == 'hogan':
        return HoganLaw(arm, impedance, singularity)
    if mode == 'force_cancel':
        return ForceCancelLaw(arm, impedance, singularity)
    basis = FourierBasis(params['adaptive.basis_terms'], params['adaptive.basis_period_s'],
                         params['adaptive.basis_constant'])
    robustness = AdaptiveRobustness(params['adaptive.robustness'], params['adaptive.weight_bound'],
                                    params['adaptive.sigma'])
    return AdaptiveLaw(arm, impedance, basis, params['adaptive.gamma'], lyapunov_q_from_parameters(params),
                       initial_weights_from_parameters(params), robustness, gate_from_parameters(params, basis),
                       params['adaptive.feedforward'])


def gate_from_parameters(params: dict, basis: FourierBasis) -> GateSettings:
    gate = GateSettings(params['adaptive.contact_force_n'], params['adaptive.contact_hold_s'],
                        params['adaptive.contact_lookback_s'], params['adaptive.leak_rate'])
    gate.check_against(1.0 / params['control_rate_hz'], basis.period)
    return gate


def effort_limiter_from_parameters(params: dict) -> EffortLimiter:
    limits = params['effort_limits']
    if len(limits) != 2:
        raise ConfigurationError(f'parameter effort_limits needs one limit per joint (2 values), got {limits!r}')
    try:
        return EffortLimiter(limits, params['max_effort_rate'])
    except ValueError as error:
        raise ConfigurationError(str(error)) from None


def reference_from_parameters(params: dict):
    kind = params['kind']
    if kind == 'fixed_point':
        return make_reference('fixed_point', position=params['center'])
    return make_reference('circle', center=params['center'], radius=params['radius'], period=params['period_s'],
                          start_phase=params['start_phase'])


# ---- any arm from its URDF (issue 9) -----------------------------------------------------------------------------
def uses_urdf(params: dict) -> bool:
    """True when a node's parameters name a URDF (else: the paper's closed-form 2-link arm)."""
    return bool(params['robot_description'].strip() or params['robot_description_file'].strip())


def locked_positions_from_parameters(params: dict, robot_joints=None) -> dict:
    """{name: position} from the 'name:position' entries of locked_joints ('*' = every other movable joint)."""
    positions = {}
    for entry in params['locked_joints']:
        name, separator, value = str(entry).rpartition(':')
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not separator or not name or not math.isfinite(number):
            raise ConfigurationError(f"locked_joints entries are 'name:position' with a finite position, got "
                                     f'{entry!r}')
        positions[name] = number
    return positions


def robot_from_parameters(params: dict, relative_to=None, gravity: float | None = None):
    """RobotModel of a node's URDF parameters (controller: ``model.gravity``, simulator: ``arm.gravity``)."""
    from fc_impedance.core.robot import RobotModel, read_description  # Pinocchio only where a URDF is used
    text, source = read_description(params['robot_description'], params['robot_description_file'], relative_to)
    positions = locked_positions_from_parameters(params)
    joints = params['joint_names']
    default = positions.pop('*', None)
    robot = RobotModel(text, joints, params['base_frame'], params['tool_frame'], positions, source=source,
                       gravity=9.81 if gravity is None else gravity)
    if default is not None and default != 0.0:
        others = {name: default for name in robot.locked_positions if name not in positions}
        robot = RobotModel(text, joints, params['base_frame'], params['tool_frame'], {**positions, **others},
                           source=source, gravity=robot.gravity)
    return robot


def task_impedance_from_parameters(params: dict, dimension: int) -> TargetImpedance:
    values = [params[name] for name in ('impedance.inertia', 'impedance.damping', 'impedance.stiffness')]
    for name, value in zip(('impedance.inertia', 'impedance.damping', 'impedance.stiffness'), values, strict=True):
        if len(value) != dimension:
            raise ConfigurationError(f"parameter {name} is the diagonal for the {dimension} coordinates of task "
                                     f"{params['task']}: give {dimension} values, got {value!r}")
    return TargetImpedance(*(np.asarray(value, dtype=float) for value in values))


def task_lyapunov_q_from_parameters(params: dict, dimension: int) -> np.ndarray:
    """(2k)×(2k) Q from the full row-major matrix or from 3 values per axis (position, cross, rate weights)."""
    values = np.asarray(params['adaptive.lyapunov_q'], dtype=float)
    size = 2 * dimension
    if dimension != 2 and values.tolist() == PAPER_LYAPUNOV_Q:
        # The default (the paper's 4x4) on another task: the paper's x-axis weights on every axis.
        values = np.tile([PAPER_LYAPUNOV_Q[0], PAPER_LYAPUNOV_Q[2], PAPER_LYAPUNOV_Q[10]], dimension)
    if values.size == size * size:
        return values.reshape(size, size)
    if values.size == 3 * dimension:
        q_matrix = np.zeros((size, size))
        for axis, (position, cross, rate) in enumerate(values.reshape(dimension, 3)):
            q_matrix[axis, axis], q_matrix[dimension + axis, dimension + axis] = position, rate
            q_matrix[axis, dimension + axis] = q_matrix[dimension + axis, axis] = cross
        return q_matrix
    raise ConfigurationError(f'parameter adaptive.lyapunov_q needs {size * size} values ({size}x{size} row-major) or '
                             f'{3 * dimension} (3 per task axis) for task {params["task"]}, got {values.size}')


def task_initial_weights_from_parameters(params: dict, axes) -> np.ndarray:
    terms = params['adaptive.basis_terms']
    weights = np.zeros((terms, len(axes)))
    for column, axis in enumerate(axes):
        leading = params[f'adaptive.initial_weights_{axis}']
        if len(leading) > terms:
            raise ConfigurationError(f'parameter adaptive.initial_weights_{axis} has {len(leading)} entries but the '
                                     f'basis has only {terms}')
        weights[:len(leading), column] = leading
    return weights


def task_law_from_parameters(params: dict, robot, mode: str | None = None):
    """The task-space law named by ``mode`` (default: the ``mode`` parameter) for ``robot`` (a RobotModel)."""
    from fc_impedance.core.task_laws import (
        PostureImpedance,
        TaskAdaptiveLaw,
        TaskForceCancelLaw,
        TaskHoganLaw,
    )
    from fc_impedance.core.task_space import TaskSpace
    mode = check_mode(params['mode'] if mode is None else mode)
    task = TaskSpace(params['task'])
    impedance = task_impedance_from_parameters(params, task.dimension)
    singularity = SingularityDamping(params['singularity.threshold'], params['singularity.max_damping'])
    posture_values = params['nullspace.posture']
    posture = PostureImpedance(params['nullspace.stiffness'], params['nullspace.damping'],
                               None if posture_values == [0.0] and robot.dof > 1 else tuple(posture_values))
    if mode == 'hogan':
        return TaskHoganLaw(robot, task, impedance, singularity, posture)
    if mode == 'force_cancel':
        return TaskForceCancelLaw(robot, task, impedance, singularity, posture)
    basis = FourierBasis(params['adaptive.basis_terms'], params['adaptive.basis_period_s'],
                         params['adaptive.basis_constant'])
    robustness = AdaptiveRobustness(params['adaptive.robustness'], params['adaptive.weight_bound'],
                                    params['adaptive.sigma'])
    return TaskAdaptiveLaw(robot, task, impedance, basis, params['adaptive.gamma'],
                           task_lyapunov_q_from_parameters(params, task.dimension),
                           task_initial_weights_from_parameters(params, task.axes), robustness, singularity, posture,
                           gate_from_parameters(params, basis), params['adaptive.feedforward'])


def pose_reference_from_parameters(params: dict):
    """A 3-D reference (PoseReference) from trajectory parameters; a 2-value centre lies in the plane z = 0."""
    from fc_impedance.core.reference import CirclePath3D, FixedPath3D, PoseReference
    from fc_impedance.core.task_space import rotation_from_rpy
    center = list(params['center'])
    if len(center) == 2:
        center.append(0.0)
    if len(center) != 3:
        raise ConfigurationError(f'parameter center needs 2 or 3 values, got {params["center"]!r}')
    rotation = rotation_from_rpy(params['orientation_rpy'])
    if params['kind'] == 'fixed_point':
        return PoseReference(FixedPath3D(center), rotation)
    return PoseReference(CirclePath3D(center, params['normal'], params['radius'], params['period_s'],
                                      params['start_phase']), rotation)
