"""The paper's arm in contact with its wall, integrated with fixed-step RK4: the builtin engine for the closed-form
arm, behind the same ``fc_sim.core.engine.Plant`` interface as the URDF engines, on plain floats (its own fast
path: the paper's 10 s run is 160 000 acceleration evaluations).

The controller is sampled (zero-order hold on torque), the plant is continuous: between two control samples the
plant takes ``substeps`` RK4 steps with the torque held. The wall is stiff (5e4 N/m, about 400 rad/s against the
arm's apparent mass), so the step must be small against 1/400 s; ``fc_sim.core.runner`` picks substeps for the paper's
scenarios such that halving the step changes the peak contact force by less than 0.1 % (test_plant.py measures it).
"""

import math

import numpy as np

from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError, DivergenceError
from fc_impedance.core.validation import as_vector
from fc_sim.core.contact import Wall


class ArmPlant:
    """State (q, q') of the true arm; ``step(torque, dt)`` advances it under a held torque in ``substeps`` RK4 steps."""

    def __init__(self, arm: TwoLinkArm, wall: Wall, q0, dq0=(0.0, 0.0),
                 max_joint_speed: float = math.inf, substeps: int = 4):
        """``max_joint_speed`` (rad/s) turns a runaway into a DivergenceError. Scenarios set it (default 10 rad/s:
        the paper's runs stay below 2.1 rad/s, while an unstable loop held by the effort limits oscillates far above
        it instead of producing NaN); the bare plant only refuses non-finite states."""
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ConfigurationError(f'physics substeps must be an integer >= 1, got {substeps!r}')
        self.arm = arm
        self.set_wall(wall)
        self.joint_names = arm.joint_names
        self.substeps = substeps
        self.max_joint_speed = max_joint_speed
        self.reset(q0, dq0)

    def reset(self, positions, velocities) -> None:
        self.q1, self.q2 = (float(v) for v in as_vector(positions, 2, 'initial joint positions'))
        self.dq1, self.dq2 = (float(v) for v in as_vector(velocities, 2, 'initial joint velocities'))
        self.time = 0.0

    @property
    def state(self) -> np.ndarray:
        return np.array([self.q1, self.q2, self.dq1, self.dq2])

    @property
    def position(self) -> np.ndarray:
        return np.array([self.q1, self.q2])

    @property
    def velocity(self) -> np.ndarray:
        return np.array([self.dq1, self.dq2])

    def joint_state(self):
        """(q, q') as tuples of floats."""
        return (self.q1, self.q2), (self.dq1, self.dq2)

    def sample(self):
        """(q, q', W) as tuples of floats: what a loop reads each step (W: the wrench on the wall, base frame; the
        contact is at the tool point, so its moment about the tool is zero)."""
        q1, q2, dq1, dq2 = self.q1, self.q2, self.dq1, self.dq2
        return (q1, q2), (dq1, dq2), (self.wall.force_scalars(*self.arm.tool_x_scalars(q1, q2, dq1, dq2)), 0.0, 0.0,
                                      0.0, 0.0, 0.0)

    def contact_wrench_scalars(self):
        """(Fx, Fy) the arm exerts on the wall at the current state."""
        x, _, j11, j12, *_ = self.arm.kinematics_scalars(self.q1, self.q2, self.dq1, self.dq2)
        return self.wall.force_scalars(x, j11 * self.dq1 + j12 * self.dq2), 0.0

    def contact_force(self) -> np.ndarray:
        """Force (N, base frame) the arm exerts on the wall: along x only (a smooth wall x = const)."""
        return np.array([self.contact_wrench_scalars()[0], 0.0, 0.0])

    def contact_wrench(self) -> np.ndarray:
        """[F; 0] (N, N m, base frame): the contact is at the tool point, so the force has no moment about it."""
        return np.array(self.sample()[2])

    def contact_point(self) -> np.ndarray:
        x, y = self.arm.kinematics_scalars(self.q1, self.q2, 0.0, 0.0)[:2]
        return np.array([x, y, 0.0])

    def holding_torque(self) -> np.ndarray:
        """g(q) of the plant's own arm: what holds it still against gravity."""
        return np.array(self.arm.dynamics_scalars(self.q1, self.q2, 0.0, 0.0)[5:7])

    def check_wall(self, plane) -> None:
        """Raise ConfigurationError unless ``plane`` (a PlaneWall) is a wall this plant models (x = const, smooth)."""
        Wall.from_plane(plane)

    def set_wall(self, wall) -> None:
        """Another wall (a Wall, or a PlaneWall it can model) from the next step on (a live parameter change)."""
        self.wall = wall if isinstance(wall, Wall) else Wall.from_plane(wall)
        self._acceleration = self.arm.wall_acceleration_function(self.wall.position_x, self.wall.stiffness,
                                                                 self.wall.damping)

    def step(self, torque, dt: float) -> None:
        """Advance by dt with the torque (tau1, tau2) held, in ``substeps`` RK4 steps; DivergenceError on runaway."""
        tau1, tau2 = torque
        substeps = self.substeps
        h = dt / substeps
        half, sixth = 0.5 * h, h / 6.0
        q1, q2, w1, w2 = self.q1, self.q2, self.dq1, self.dq2
        accel = self._acceleration
        for _ in range(substeps):  # each stage's velocity computed once: it is both a state and a slope
            a1, a2 = accel(q1, q2, w1, w2, tau1, tau2)
            v1, v2 = w1 + half * a1, w2 + half * a2
            b1, b2 = accel(q1 + half * w1, q2 + half * w2, v1, v2, tau1, tau2)
            u1, u2 = w1 + half * b1, w2 + half * b2
            c1, c2 = accel(q1 + half * v1, q2 + half * v2, u1, u2, tau1, tau2)
            s1, s2 = w1 + h * c1, w2 + h * c2
            e1, e2 = accel(q1 + h * u1, q2 + h * u2, s1, s2, tau1, tau2)
            q1 += sixth * (w1 + 2.0 * v1 + 2.0 * u1 + s1)
            q2 += sixth * (w2 + 2.0 * v2 + 2.0 * u2 + s2)
            w1 += sixth * (a1 + 2.0 * b1 + 2.0 * c1 + e1)
            w2 += sixth * (a2 + 2.0 * b2 + 2.0 * c2 + e2)
        limit = self.max_joint_speed
        if not (math.isfinite(q1) and math.isfinite(q2) and abs(w1) <= limit and abs(w2) <= limit):
            raise DivergenceError(
                f'the plant diverged at t = {self.time + dt:.4f} s (q = [{q1:.4g}, {q2:.4g}], '
                f"q' = [{w1:.4g}, {w2:.4g}] rad/s, limit {limit:g}); the loop is unstable: check the control "
                'rate, the delay and the gains')
        self.q1, self.q2, self.dq1, self.dq2 = q1, q2, w1, w2
        self.time += dt
