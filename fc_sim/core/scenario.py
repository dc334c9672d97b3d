"""A scenario: the simulator's, controller's and trajectory's parameters from one ROS 2 parameter file."""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fc_impedance.core.builders import (
    DESCRIPTION_PARAMETERS,
    effort_limiter_from_parameters,
    law_from_parameters,
    model_from_parameters,
    pose_reference_from_parameters,
    reference_from_parameters,
    uses_urdf,
)
from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.core.force_control import parse_target_schedule
from fc_impedance.core.parameters import (
    CONTROL_RATE_SPEC,
    CONTROLLER_SPECS,
    JOINT_NAMES_SPEC,
    JOINTS_ALIAS_SPEC,
    REALTIME_SCHEDULING_SPECS,
    TRAJECTORY_SPECS,
    ParameterSpec,
    arm_parameter_specs,
    load_parameter_file,
    resolve_parameters,
    robot_parameter_specs,
)
from fc_impedance.core.pressing import force_control_from_parameters
from fc_impedance.core.sampling import require_sampled_stability
from fc_sim.core.contact import PlaneWall, Wall
from fc_sim.core.engine import ENGINES
from fc_sim.core.plants import plane_wall_from_parameters, plant_from_parameters

SIMULATOR_SPECS = [
    CONTROL_RATE_SPEC,
    JOINT_NAMES_SPEC,
    JOINTS_ALIAS_SPEC,
    ParameterSpec('physics_substeps', 4, 'RK4 steps of the plant per control period (torque held)', 1, 10000,
                  read_only=True),
    ParameterSpec('duration_s', 10.0, 'scenario length (s); 0 runs until stopped', 0.0, 1e7),
    ParameterSpec('initial_positions', [0.0022, 1.5019], 'q(0) (rad)', read_only=True),
    ParameterSpec('initial_velocities', [0.0, 0.0], "q'(0) (rad/s)", read_only=True),
    *arm_parameter_specs('arm', 'true (simulated) arm:'),
    ParameterSpec('max_joint_speed', 10.0, 'a joint faster than this (rad/s) stops the run as diverged',
                  1e-3, 1e6),
    ParameterSpec('engine', 'builtin', 'plant engine: builtin (Pinocchio ABA + RK4 substeps; the closed form for the '
                  "paper's arm) or mujoco", choices=ENGINES, read_only=True),
    *robot_parameter_specs('true (simulated) arm:'),
    ParameterSpec('contact_offset', [0.0, 0.0, 0.0], "the tool's contact point: offset from tool_frame's origin in "
                  'its axes (m)', read_only=True),
    ParameterSpec('wall.point', [0.95, 0.0, 0.0], 'a point of the wall plane (m, base frame)', read_only=True),
    ParameterSpec('wall.normal', [1.0, 0.0, 0.0], 'wall normal (base frame), pointing from free space into the wall',
                  read_only=True),
    ParameterSpec('wall.stiffness', 5.0e4, 'wall stiffness (N/m)', 0.0, 1e9),
    ParameterSpec('wall.damping', 0.0, 'wall damping (N s/m)', 0.0, 1e7),
    ParameterSpec('wall.friction', 0.0, 'Coulomb friction coefficient of the wall (mujoco only; the builtin wall is '
                  'smooth)', 0.0, 10.0, read_only=True),
    ParameterSpec('joint_armature', [0.0], 'mujoco: rotor inertia per joint (kg m^2; one value for all) that the '
                  "controller's URDF model does not know", read_only=True),
    ParameterSpec('joint_damping', [0.0], 'mujoco: viscous joint damping per joint (N m s/rad; one value for all)',
                  read_only=True),
    ParameterSpec('joint_friction', [0.0], 'mujoco: dry joint friction per joint (N m; one value for all)',
                  read_only=True),
    # How the simulator node keeps time (the offline runner ignores these).
    ParameterSpec('timing', 'lockstep', 'lockstep: advance only when the command for the current step has arrived '
                  '(deterministic, needs publish_clock); realtime: step on a wall-clock timer, hold the last command',
                  choices=('lockstep', 'realtime'), read_only=True),
    ParameterSpec('publish_clock', True, 'publish /clock (sim time t_k = k / control_rate_hz); lockstep needs it',
                  read_only=True),
    # 30 s: a controller respawned by ros2 launch answered 4.2-5.8 s after its kill -9 here, one restarted by hand
    # 5 s after the kill 7.8-9.8 s after it, with two busy loops beside (bench/bench_restart.py).
    ParameterSpec('lockstep_timeout_s', 30.0, 'wall seconds to wait for the command of a step (lockstep, and the '
                  'first command in both modes) before failing with an error; covers a controller restarted or '
                  'respawned mid-run', 0.01, 1e6),
    ParameterSpec('pacing_window', 50, 'lockstep: steps the run may be ahead of the slowest pacer (a recorder that '
                  'acknowledges the steps it took, on /lockstep/progress); below the streams\' depth of 100, so no '
                  'writer overwrites a sample a pacer has not taken', 1, 90, read_only=True),
    ParameterSpec('pacing_timeout_s', 5.0, 'lockstep: wall seconds a step waits for a silent pacer before the run '
                  'goes on without it (WARN; it is waited for again once it has caught up)', 0.01, 1e6,
                  read_only=True),
    ParameterSpec('startup_timeout_s', 60.0, 'wall seconds to wait for a controller to be matched on /joint_states '
                  'and /effort_controller/commands before failing; 0 waits forever', 0.0, 1e6),
    ParameterSpec('command_timeout_s', 0.02, 'realtime: a command older than this (wall s) is stale; the simulator '
                  'then applies command_fallback and reports it, once per timeout episode', 1e-4, 1e3),
    ParameterSpec('command_fallback', 'hold', 'realtime, commands stale: hold (gravity of the plant\'s own model '
                  'minus joint damping, as a real arm\'s controller holds it), position (also a joint spring to the '
                  'posture where commands stopped) or zero (no torque, only on request)',
                  choices=('hold', 'position', 'zero')),
    ParameterSpec('command_fallback_damping', 2.0, 'joint damping of the hold and position fallbacks (N m s/rad)',
                  0.0, 1e6),
    ParameterSpec('command_fallback_stiffness', 50.0, 'joint stiffness of the position fallback (N m/rad)',
                  0.0, 1e6),
    ParameterSpec('realtime_warmup_s', 0.1, 'realtime: the first this many seconds of sim time step as in lockstep '
                  '(each step on its command), then the wall-clock timer takes over: the first messages between '
                  'processes take milliseconds, and a command held that long in the stiff initial transient '
                  '(50 mm of error) makes the plant diverge within 10 ms; 0: the timer from step 0', 0.0, 1e6),
    ParameterSpec('wait_for_subscribers', 1, 'start (step 0) only once /joint_states has this many matched '
                  'subscriptions: 1 for the controller, one more for each observer in another process that must see '
                  'the run from its first step (a recorder, a test)', 1, 1000),
    ParameterSpec('exit_when_finished', True, 'the simulator executable exits (code 0) once duration_s is reached; '
                  'in-process bring-up stops on the finished flag instead'),
    *REALTIME_SCHEDULING_SPECS,
]

NODE_NAMES = ('simulator', 'impedance_controller', 'trajectory')


@dataclass
class Scenario:
    """Everything one closed-loop run needs, validated: the three nodes' resolved parameters."""

    name: str
    simulator: dict
    controller: dict
    trajectory: dict
    path: Path | None = None
    #: Loaded with the sampled-stability check (False: an offline study of gains it would refuse).
    stability_checked: bool = True

    @property
    def control_period(self) -> float:
        return 1.0 / self.simulator['control_rate_hz']

    @property
    def steps(self) -> int:
        return int(round(self.simulator['duration_s'] * self.simulator['control_rate_hz']))

    @property
    def reference_period(self) -> float | None:
        """The reference's period (s) when it repeats (a circle), else None (a fixed point)."""
        return self.trajectory['period_s'] if self.trajectory['kind'] == 'circle' else None

    @property
    def whole_periods(self) -> int:
        """How many whole periods of the reference the run lasts (0 without a periodic reference)."""
        period = self.reference_period
        return 0 if period is None else int(math.floor(self.simulator['duration_s'] / period + 1e-9))

    def check_periods(self) -> None:
        """Refuse what would make per-period figures or the adaptive basis meaningless (ConfigurationError):

        - a run longer than one period of the reference that is not a whole number of periods (its figures are
          reported per period, and a partial last period would be compared with whole ones);
        - an adaptive law whose Fourier basis period is not the reference's: h(t) repeats with the reference, and a
          basis of another period can represent it only by chance."""
        period = self.reference_period
        if period is None:
            return
        duration = self.simulator['duration_s']
        periods = duration / period
        if duration > period and abs(periods - round(periods)) > 1e-9 * max(1.0, periods):
            below, above = math.floor(periods) * period, math.ceil(periods) * period
            raise ConfigurationError(
                f"simulator duration_s {duration:g} s is not a whole number of reference periods (trajectory period_s "
                f'{period:g} s): make it {below:g} or {above:g} s, or at most one period')
        basis_period = self.controller['adaptive.basis_period_s']
        if self.controller['mode'] == 'adaptive' and abs(basis_period - period) > 1e-9 * period:
            raise ConfigurationError(
                f"adaptive.basis_period_s {basis_period:g} s is not the reference's period (trajectory period_s "
                f'{period:g} s): h(t) repeats with the reference; set basis_period_s to {period:g}')

    @property
    def folder(self):
        return self.path.parent if self.path is not None else None

    @property
    def uses_urdf(self) -> bool:
        """True when the controller's model is a URDF (else: the paper's closed-form arm)."""
        return uses_urdf(self.controller)

    def _simulator_description(self) -> dict:
        """The simulator's parameters, with the controller's URDF when it names none of its own."""
        if uses_urdf(self.simulator) or not self.uses_urdf:
            return self.simulator
        return {**self.simulator, **{name: self.controller[name] for name in DESCRIPTION_PARAMETERS}}

    def controller_model(self):
        """The controller's model of the arm (its URDF's, or the paper's closed-form arm from ``model.*``)."""
        return model_from_parameters(self.controller, 'model', self.folder)

    def plant_model(self):
        """The simulator's own model of the arm (it may differ from the controller's): its URDF's, the controller's
        URDF when it names none, or the paper's arm from ``arm.*``."""
        return model_from_parameters(self._simulator_description(), 'arm', self.folder)

    def law(self, mode: str | None = None, model=None):
        return law_from_parameters(self.controller, self.controller_model() if model is None else model, mode)

    def effort_limiter(self):
        return effort_limiter_from_parameters(self.controller, len(self.controller['joint_names']))

    def make_controller(self, model=None, log=None):
        """The scenario's ImpedanceController (sim time), as the controller node builds it."""
        from fc_impedance.core.controller import ImpedanceController
        return ImpedanceController(self.controller, self.controller_model() if model is None else model,
                                   sim_time=True, log=log, check_stability=self.stability_checked)

    def pose_reference(self):
        return pose_reference_from_parameters(self.trajectory)

    def reference(self):
        """The planar reference (x-y), for the analyses of the paper's plane."""
        return reference_from_parameters(self.trajectory)

    def plane_wall(self) -> PlaneWall:
        return plane_wall_from_parameters(self.simulator)

    def wall(self):
        """The paper's wall x = const, for the analyses of its plane (wall.normal must be +x)."""
        return Wall.from_plane(self.plane_wall())

    def plant(self, engine: str | None = None, substeps: int | None = None):
        """A fresh engine (fc_sim.core.engine.Plant) at the scenario's initial state."""
        return plant_from_parameters(self._simulator_description(), self.folder, engine, substeps)

    def initial_state(self):
        q0 = np.asarray(self.simulator['initial_positions'], dtype=float)
        dq0 = np.asarray(self.simulator['initial_velocities'], dtype=float)
        joints = len(self.simulator['joint_names'])
        for name, value in (('initial_positions', q0), ('initial_velocities', dq0)):
            if value.shape != (joints,):
                raise ConfigurationError(f'simulator parameter {name} needs {joints} values (one per joint), got '
                                         f'{value.tolist()}')
        return q0, dq0

    def check_sampled_stability(self):
        """Refuse a control rate too slow for the impedance (UnstableSamplingError), for the law of this mode.

        The contact case needs the arm's apparent mass where it meets the wall: beside the deepest points of the
        reference where the model can place the arm there (the paper's arm, by its inverse kinematics), else at the
        initial posture along the wall normal."""
        model = self.controller_model()
        law = self.law(model=model)
        q0, _ = self.initial_state()
        law.require_regular(q0, 'the initial posture (simulator initial_positions)')
        mode = self.controller['mode']
        if hasattr(model, 'inverse_kinematics'):
            reference, wall, period = self.reference(), self.wall(), self.trajectory['period_s']
            apparent = contact_apparent_mass(model, reference, wall, period)
            # The adaptive law never uses the model's masses; this check still needs an estimate of the arm's inertia
            # and takes it from the controller's model parameters (the paper's values unless set).
            law_inertia = path_apparent_masses(model, reference, wall, period) if mode == 'adaptive' else None
        else:
            state = model.state(q0, np.zeros_like(q0))
            jacobian = state.jacobian[law.task.rows]
            mobility = jacobian @ np.linalg.solve(state.mass_matrix, jacobian.T)  # Λ^-1
            normal = np.zeros(law.task.dimension)
            linear = min(3, law.task.dimension)
            normal[:linear] = np.asarray(self.plane_wall().normal)[:linear]
            apparent = 1.0 / float(normal @ mobility @ normal) if np.linalg.norm(normal) > 0 else 1.0
            law_inertia = 1.0 / np.diag(mobility) if mode == 'adaptive' else None
        return require_sampled_stability(
            law.impedance, self.control_period, min_decay_rate=self.controller['stability.min_decay_rate'],
            wall_stiffness=self.controller['stability.contact_stiffness'], apparent_mass=apparent,
            force_feedback=mode == 'hogan', law_inertia=law_inertia)


def contact_apparent_mass(arm, reference, wall, period, samples=200) -> float:
    """Smallest apparent mass along x where the reference enters the wall (stiffest contact mode).

    Evaluated at the wall surface beside each reference point inside it; at the reference start if none is.
    """
    masses = []
    for t in np.linspace(0.0, period, samples, endpoint=False):
        xd, yd = reference.sample(t).position
        if xd > wall.position_x:
            try:
                masses.append(arm.apparent_mass(arm.inverse_kinematics([wall.position_x, yd])))
            except ConfigurationError:
                continue
    if not masses:
        start = reference.sample(0.0).position
        masses.append(arm.apparent_mass(arm.inverse_kinematics(start)))
    return float(min(masses))


def path_apparent_masses(arm, reference, wall, period, samples=200):
    """Smallest apparent masses along x and y over the reference path (points beyond the wall moved onto it)."""
    masses = []
    for t in np.linspace(0.0, period, samples, endpoint=False):
        xd, yd = reference.sample(t).position
        try:
            q = arm.inverse_kinematics([min(xd, wall.position_x), yd])
        except ConfigurationError:
            continue
        masses.append((arm.apparent_mass(q, (1.0, 0.0)), arm.apparent_mass(q, (0.0, 1.0))))
    if not masses:
        raise ConfigurationError('the reference path is outside the reach of the arm model')
    return np.min(np.array(masses), axis=0)


def load_scenario(path, check_stability: bool = True) -> Scenario:
    """Read and validate ``config/<name>.yaml``; the scenario's name is the file's stem."""
    path = Path(path)
    parameter_file = load_parameter_file(path)
    nodes = parameter_file.node_names()
    missing = [name for name in NODE_NAMES if name not in nodes]
    if missing:
        raise ConfigurationError(f"{path}: missing node section(s) {', '.join(missing)} (each as "
                                 '<node>: {ros__parameters: ...})')
    extra = sorted(set(nodes) - set(NODE_NAMES) - {'recorder'})
    if extra:
        raise ConfigurationError(f"{path}: unknown node section(s) {', '.join(extra)}; expected "
                                 f"{', '.join(NODE_NAMES)}")

    def resolved(specs, node_name):
        values, own = parameter_file.values_for(node_name)
        return resolve_parameters(specs, values, node_name, checked_names=own)

    try:
        scenario = Scenario(
            name=path.stem,
            simulator=resolved(SIMULATOR_SPECS, 'simulator'),
            controller=resolved(CONTROLLER_SPECS, 'impedance_controller'),
            trajectory=resolved(TRAJECTORY_SPECS, 'trajectory'), path=path, stability_checked=check_stability)
        if scenario.simulator['control_rate_hz'] != scenario.controller['control_rate_hz']:
            raise ConfigurationError(
                f"control_rate_hz differs between simulator ({scenario.simulator['control_rate_hz']:g}) and "
                f"impedance_controller ({scenario.controller['control_rate_hz']:g}); set it once under /**")
        law = scenario.law()  # builds and validates the model and the law (impedance SPD, Q SPD, basis, weights)
        force_control_from_parameters(scenario.controller, law.task, law.robot)
        scenario.effort_limiter()
        scenario.pose_reference()
        parse_target_schedule(scenario.trajectory['target_wrench.schedule'])
        scenario.initial_state()
        scenario.check_periods()
        if check_stability:
            scenario.check_sampled_stability()
    except FcImpedanceError as error:  # keep the specific class (UnstableSamplingError, ImpedanceError, ...)
        raise type(error)(f'{path}: {error}') from None
    except ValueError as error:
        raise ConfigurationError(f'{path}: {error}') from None
    return scenario
