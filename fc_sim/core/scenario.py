"""A scenario: the simulator's, controller's and trajectory's parameters from one ROS 2 parameter file."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.core.parameters import (
    CONTROL_RATE_SPEC,
    CONTROLLER_SPECS,
    JOINT_NAMES_SPEC,
    TRAJECTORY_SPECS,
    ParameterSpec,
    arm_from_parameters,
    arm_parameter_specs,
    effort_limiter_from_parameters,
    impedance_from_parameters,
    law_from_parameters,
    load_parameter_file,
    reference_from_parameters,
    resolve_parameters,
)
from fc_impedance.core.sampling import require_sampled_stability
from fc_sim.core.contact import Wall

SIMULATOR_SPECS = [
    CONTROL_RATE_SPEC,
    JOINT_NAMES_SPEC,
    ParameterSpec('physics_substeps', 4, 'RK4 steps of the plant per control period (torque held)', 1, 10000,
                  read_only=True),
    ParameterSpec('duration_s', 10.0, 'scenario length (s); 0 runs until stopped', 0.0, 1e7),
    ParameterSpec('initial_positions', [0.0022, 1.5019], 'q(0) (rad)', read_only=True),
    ParameterSpec('initial_velocities', [0.0, 0.0], "q'(0) (rad/s)", read_only=True),
    *arm_parameter_specs('arm', 'true (simulated) arm:'),
    ParameterSpec('max_joint_speed', 10.0, 'a joint faster than this (rad/s) stops the run as diverged',
                  1e-3, 1e6),
    ParameterSpec('wall.position_x', 0.95, 'the wall is the plane x = position_x (m)', -100.0, 100.0),
    ParameterSpec('wall.stiffness', 5.0e4, 'wall stiffness (N/m)', 0.0, 1e9),
    ParameterSpec('wall.damping', 0.0, 'wall damping (N s/m)', 0.0, 1e7),
    # How the simulator node keeps time (the offline runner ignores these).
    ParameterSpec('timing', 'lockstep', 'lockstep: advance only when the command for the current step has arrived '
                  '(deterministic, needs publish_clock); realtime: step on a wall-clock timer, hold the last command',
                  choices=('lockstep', 'realtime'), read_only=True),
    ParameterSpec('publish_clock', True, 'publish /clock (sim time t_k = k / control_rate_hz); lockstep needs it',
                  read_only=True),
    ParameterSpec('lockstep_timeout_s', 5.0, 'wall seconds to wait for the command of a step (lockstep, and the '
                  'first command in both modes) before failing with an error', 0.01, 1e6),
    ParameterSpec('startup_timeout_s', 60.0, 'wall seconds to wait for a controller to be matched on /joint_states '
                  'and /effort_controller/commands before failing; 0 waits forever', 0.0, 1e6),
    ParameterSpec('command_timeout_s', 0.02, 'realtime: a command older than this (wall s) is stale; the simulator '
                  'then applies zero torque and reports it, once per timeout episode', 1e-4, 1e3),
    ParameterSpec('wait_for_subscribers', 1, 'start (step 0) only once /joint_states has this many matched '
                  'subscriptions: 1 for the controller, one more for each observer in another process that must see '
                  'the run from its first step (a recorder, a test)', 1, 1000),
    ParameterSpec('exit_when_finished', True, 'the simulator executable exits (code 0) once duration_s is reached; '
                  'in-process bring-up stops on the finished flag instead'),
]

NODE_NAMES = ('simulator', 'impedance_controller', 'trajectory')


@dataclass
class Scenario:
    """Everything one closed-loop run needs, validated."""

    name: str
    simulator: dict
    controller: dict
    trajectory: dict

    @property
    def control_period(self) -> float:
        return 1.0 / self.simulator['control_rate_hz']

    @property
    def steps(self) -> int:
        return int(round(self.simulator['duration_s'] * self.simulator['control_rate_hz']))

    def plant_arm(self):
        return arm_from_parameters(self.simulator, 'arm')

    def controller_arm(self):
        return arm_from_parameters(self.controller, 'model')

    def wall(self) -> Wall:
        return Wall(self.simulator['wall.position_x'], self.simulator['wall.stiffness'],
                    self.simulator['wall.damping'])

    def law(self):
        return law_from_parameters(self.controller)

    def effort_limiter(self):
        return effort_limiter_from_parameters(self.controller)

    def reference(self):
        return reference_from_parameters(self.trajectory)

    def initial_state(self):
        q0 = np.asarray(self.simulator['initial_positions'], dtype=float)
        dq0 = np.asarray(self.simulator['initial_velocities'], dtype=float)
        for name, value in (('initial_positions', q0), ('initial_velocities', dq0)):
            if value.shape != (2,):
                raise ConfigurationError(f'simulator parameter {name} needs 2 values, got {value.tolist()}')
        return q0, dq0

    def check_sampled_stability(self):
        """Refuse a control rate too slow for the impedance (UnstableSamplingError), for the law of this mode."""
        arm = self.controller_arm()
        reference, wall, period = self.reference(), self.wall(), self.trajectory['period_s']
        mode = self.controller['mode']
        # The adaptive law never uses the model's masses; this check still needs an estimate of the arm's inertia
        # and takes it from the controller's model parameters (the paper's values unless set).
        law_inertia = path_apparent_masses(arm, reference, wall, period) if mode == 'adaptive' else None
        return require_sampled_stability(
            impedance_from_parameters(self.controller), self.control_period,
            min_decay_rate=self.controller['stability.min_decay_rate'],
            wall_stiffness=self.controller['stability.contact_stiffness'],
            apparent_mass=contact_apparent_mass(arm, reference, wall, period),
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
            trajectory=resolved(TRAJECTORY_SPECS, 'trajectory'))
        if scenario.simulator['control_rate_hz'] != scenario.controller['control_rate_hz']:
            raise ConfigurationError(
                f"control_rate_hz differs between simulator ({scenario.simulator['control_rate_hz']:g}) and "
                f"impedance_controller ({scenario.controller['control_rate_hz']:g}); set it once under /**")
        scenario.law()  # builds and validates the law (impedance SPD, Q SPD, basis, weights)
        scenario.effort_limiter()
        scenario.initial_state()
        if check_stability:
            scenario.check_sampled_stability()
    except FcImpedanceError as error:  # keep the specific class (UnstableSamplingError, ImpedanceError, ...)
        raise type(error)(f'{path}: {error}') from None
    except ValueError as error:
        raise ConfigurationError(f'{path}: {error}') from None
    return scenario
