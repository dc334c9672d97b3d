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

import yaml

from fc_impedance.core.arm import ArmParameters
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.laws import FEEDFORWARDS, MODES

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
    """The arm as a URDF: empty robot_description and robot_description_file select the paper's closed-form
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
    ParameterSpec('force_cancel.coupling', 'full', 'task pose, force_cancel: full (eq. 12 as written; a force at '
                  'the tool also turns it, through M Λ^-1 of eq. 13) or decoupled (the feedback through the '
                  'block-diagonal Λ: at rest a force leaves the orientation alone and the translation as eq. 13; '
                  'costs coupled free-space error modes, docs/task_space.md)', choices=('full', 'decoupled'),
                  read_only=True),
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
    # Fault tolerance: what the controller does with bad, stale or late inputs.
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
    ParameterSpec('wrench.timeout_s', 0.05, 'hogan: a step waits this long (wall s while the process runs) for '
                  'the wrench with its stamp before the sensor counts as failed', 1e-4, 1e3),
    ParameterSpec('wrench.fallback', 'force_cancel', 'hogan with a failed force sensor (wrench missing or non-finite): '
                  'force_cancel (the same law without the force term) or none (stop commanding)',
                  choices=('force_cancel', 'none')),
    ParameterSpec('wrench.recover', False, 'return from the fallback to hogan once valid wrenches arrive again '
                  '(else the fallback holds until ~/reset_fault or a change of mode)'),
    ParameterSpec('wrench_estimate.cutoff_hz', 50.0, 'low-pass cutoff of the sensorless wrench estimate published '
                  'on ~/wrench_estimate (Hz, below half the control rate)', 1e-3, 1e6),
    # Force control (docs/force_control.md): an outer loop that moves the equilibrium along chosen axes.
    ParameterSpec('force_control.autostart', False, 'press from the first step (after a calibration at start, if '
                  'any); at run time ~/start_force_control and ~/stop_force_control switch it', read_only=True),
    ParameterSpec('force_control.frame', 'base', 'frame of the force-controlled axes and of the target: base (the '
                  "base frame's axes) or tool (the tool frame as the reference holds it; task pose)",
                  choices=('base', 'tool')),
    ParameterSpec('force_control.selection', [True, False, False], 'force-controlled axes x, y, z of that frame; the '
                  'others follow /reference under the target impedance'),
    ParameterSpec('force_control.target', [0.0, 0.0, 0.0], 'force (N) the tool exerts on the surface along the axes '
                  'of that frame (zero on the axes not selected); at run time ~/target_wrench'),
    ParameterSpec('force_control.approach_speed_mps', 0.02, 'largest speed of the equilibrium along a force axis '
                  'while that axis is not in contact: the tool seeks the surface at this speed (m/s)', 1e-6, 10.0),
    ParameterSpec('force_control.max_speed_mps', 0.1, 'largest speed of the equilibrium along a force axis in contact '
                  '(m/s; at least the approach speed)', 1e-6, 10.0),
    ParameterSpec('force_control.max_deviation_m', 0.05, 'largest distance of the equilibrium from /reference along '
                  'a force axis: where no surface is found the tool stops there and holds (m)', 1e-6, 10.0),
    ParameterSpec('force_control.max_force_n', 50.0, 'largest target force (N); steps that measure more are '
                  'counted in the status', 1e-3, 1e6),
    ParameterSpec('force_control.bandwidth_hz', 4.0, 'bandwidth of the force loop against a rigid surface (Hz; '
                  'below 1/20 of the control rate): the force settles in about 0.5 / bandwidth_hz s', 1e-3, 1e4),
    ParameterSpec('force_control.contact_force_n', 1.0, 'an axis is in contact once its force reaches this, in the '
                  "target's direction (N; above the estimate's free-space error)", 0.0, 1e6),
    # Calibration of the sensorless estimate (fc_impedance/core/estimate_calibration.py): ~/calibrate.
    ParameterSpec('calibration.file', '', 'YAML file of the estimate\'s calibration: read at start when it exists, '
                  'written by each calibration; empty: kept in memory only', read_only=True),
    ParameterSpec('calibration.at_start', False, 'calibrate in free space from the first step (before '
                  'force_control.autostart)', read_only=True),
    ParameterSpec('calibration.duration_s', 4.0, 'length of the calibration motion (s)', 0.1, 1e4),
    ParameterSpec('calibration.amplitude_m', 0.01, 'amplitude of the calibration motion about /reference on each '
                  'translation axis of the task (m): the tool must be free of contact that far', 1e-5, 1.0),
    ParameterSpec('calibration.period_s', 1.0, 'period of the slowest component of the calibration motion (s)',
                  1e-2, 1e4),
    *REALTIME_SCHEDULING_SPECS,
]

TRAJECTORY_SPECS = [
    CONTROL_RATE_SPEC,  # publication rate on the wall clock when not on sim time
    ParameterSpec('kind', 'circle', 'reference shape: circle, fixed_point or slide',
                  choices=('circle', 'fixed_point', 'slide')),
    ParameterSpec('center', [0.8, 1.0], 'circle centre (m, base frame; 2 values: the x-y plane, 3: 3-D), the point '
                  'held by fixed_point, or where slide starts and ends'),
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
    ParameterSpec('slide.direction', [1.0, 0.0, 0.0], 'slide: direction of the stroke (base frame)'),
    ParameterSpec('slide.distance_m', 0.15, 'slide: length of the stroke out (and back) (m)', 1e-6, 100.0),
    ParameterSpec('slide.speed_mps', 0.05, 'slide: speed of the stroke (m/s)', 1e-6, 100.0),
    ParameterSpec('slide.acceleration_mps2', 0.5, 'slide: acceleration at both ends of each stroke (m/s^2)',
                  1e-6, 1e4),
    ParameterSpec('slide.start_s', 0.0, 'slide: the reference rests at centre until then (s)', 0.0, 1e6),
    ParameterSpec('slide.hold_s', 0.0, 'slide: rest at the far end before coming back (s)', 0.0, 1e6),
    ParameterSpec('target_wrench.schedule', [''], "set-points of force control to publish on target_wrench.topic "
                  "at sim times: entries 'time_s: fx fy fz' (N, in target_wrench.frame_id); [''] publishes none",
                  read_only=True),
    ParameterSpec('target_wrench.frame_id', '', "frame of the scheduled set-points: '' (the controller's "
                  'force_control.frame), its base frame or its tool frame', read_only=True),
    ParameterSpec('target_wrench.topic', '/impedance_controller/target_wrench', 'where the scheduled set-points go',
                  read_only=True),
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


def read_yaml_file(path: Path, loader, what: str, error=ConfigurationError):
    """The document of a YAML file read with ``loader`` (a SafeLoader subclass); ``error`` with one line a user
    can act on (the path, and the line of a syntax error) when it cannot be read or is not YAML."""
    try:
        return yaml.load(path.read_text(), Loader=loader)  # noqa: S506 (a SafeLoader subclass)
    except OSError as failure:
        raise error(f'cannot read {what} {path}: {failure.strerror}') from None
    except yaml.YAMLError as failure:
        mark = getattr(failure, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise error(f'{path} is not valid YAML{where}: {getattr(failure, "problem", failure)}') from None


def load_parameter_file(path) -> ParameterFile:
    """Read a ROS 2 parameter YAML file (``node: {ros__parameters: {...}}``, nested keys become dotted names)."""
    path = Path(path)
    document = read_yaml_file(path, _RosYamlLoader, 'parameter file')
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
