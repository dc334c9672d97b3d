"""What the target impedance itself predicts for any arm (contact force, free-space error, orientation): eq. (9) / (13)
generalised.

With the model exact, Hogan's law makes the tool obey M e'' + B e' + K e = -F (eq. 9) and the force-cancel law
M e'' + B e' + K e = -M Λ(q)^-1 F (eq. 13 with the operational-space inertia Λ = (J D^-1 J^T)^-1 in place of D_x).
Against a wall of stiffness k_w (F = k_w max(0, depth) n at the task point), both are closed loops in the task
coordinates alone, except for the configuration in Λ(q). ``predict_closed_loop`` integrates that loop along
the scenario's reference (RK4, 1 ms: the fastest contact mode of the paper's arm and the Panda is about
230 rad/s) and carries the configuration along as the law moves it, q'' = J̄ (x'' - J' q') + D^-1 N^T tau_0
(J̄ = D^-1 J^T Λ; tau_0 the null-space posture torque, which a redundant arm's null space, 4-D for the Panda's
position task, follows), with the task part of q' set to J̄ x' at every step, so Λ(q) is taken on the arm's path.
It knows nothing of the plant: a measured value that differs from it says the arm did not behave as the target
impedance promises. With the force-cancel law's ``coupling`` decoupled
(pose task) the loop integrated is the one that law makes: Λ e'' + Λ_bd M^-1 (B e' + K e) = -F.
"""

from dataclasses import dataclass

import numpy as np

from fc_impedance.analysis.metrics import FREE_SPACE_AFTER_S
from fc_impedance.core.task_space import block_diagonal_inertia_times

#: Integration step (s) of the prediction.
PREDICTION_STEP_S = 1.0e-3


@dataclass(frozen=True, eq=False)
class PredictedRun:
    """The target closed loop on the runner's sample grid: t (s), the task error e (task coordinates; for the pose
    task rows 3-5 are log(R R_d^T)) and |F| (N) the wall force, per sample."""

    t: np.ndarray
    error: np.ndarray
    force: np.ndarray

    @property
    def peak_contact_force_n(self) -> float:
        return float(self.force.max())

    @property
    def free_space_rms_error_m(self) -> float:
        """As the measured metric: |e| of the position rows, after FREE_SPACE_AFTER_S and outside contact."""
        free = (self.t > FREE_SPACE_AFTER_S) & (self.force <= 0.0)
        rows = min(self.error.shape[1], 3)
        return float(np.sqrt(np.mean(np.sum(self.error[free, :rows] ** 2, axis=1)))) if free.any() else float('nan')

    @property
    def max_orientation_error_rad(self) -> float:
        """The largest |log(R R_d^T)| (pose task; NaN for the others)."""
        return float(np.linalg.norm(self.error[:, 3:], axis=1).max()) if self.error.shape[1] == 6 else float('nan')


def predict_peak_contact_force(scenario, mode: str | None = None) -> float:
    """Peak |F| (N) of the target closed loop against the scenario's wall, for ``mode`` hogan or force_cancel."""
    return predict_closed_loop(scenario, mode).peak_contact_force_n


def predict_closed_loop(scenario, mode: str | None = None) -> PredictedRun:
    """The target closed loop of ``mode`` (hogan or force_cancel) along the scenario's reference, sampled at the
    scenario's steps: what the arm does if it behaves exactly as the target impedance promises."""
    mode = scenario.controller['mode'] if mode is None else mode
    if mode not in ('hogan', 'force_cancel'):
        raise ValueError(f'the target impedance predicts the contact force of hogan and force_cancel, not {mode!r}')
    law = scenario.law('force_cancel')  # its model, task and impedance
    robot, task = law.robot, law.task
    reference = scenario.pose_reference()
    wall = scenario.plane_wall()
    q0 = scenario.initial_state()[0]
    inertia, damping, stiffness = law.impedance.inertia, law.impedance.damping, law.impedance.stiffness
    inertia_inv = law.impedance.inertia_inv
    normal, point = np.asarray(wall.normal), np.asarray(wall.point)
    linear = min(task.dimension, 3)
    position0, rotation0 = robot.tool_pose(q0)
    sample0 = reference.sample_pose(0.0)
    velocity_desired, _ = task.desired(sample0)
    error = task.task_position(position0, rotation0, sample0.rotation) - task.task_position(
        sample0.position, sample0.rotation, sample0.rotation)
    error_rate = -velocity_desired
    q, dq = (np.array(value, dtype=float) for value in scenario.initial_state())
    posture_q = q.copy() if law.posture.posture is None else np.array(law.posture.posture, dtype=float)
    posture_stiffness = law.posture.stiffness if law.redundant else 0.0
    posture_damping = law.posture.damping if law.redundant else 0.0
    k_w, c_w = wall.stiffness, wall.damping
    decoupled = mode == 'force_cancel' and getattr(law, 'coupling', 'full') == 'decoupled'

    def wall_force(t, e, de):
        sample = reference.sample_pose(t)
        tool = np.zeros(3)
        tool[:linear] = sample.position[:linear] + e[:linear]
        if linear == 2:
            tool[2] = sample.position[2]
        velocity = np.zeros(3)
        desired_rate, _ = task.desired(sample)
        velocity[:linear] = desired_rate[:linear] + de[:linear]
        depth = float((tool - point) @ normal)
        if depth <= 0.0:
            return np.zeros(task.dimension), 0.0
        magnitude = max(k_w * depth + c_w * float(velocity @ normal), 0.0)
        force = np.zeros(task.dimension)
        force[:linear] = magnitude * normal[:linear]
        return force, magnitude

    def acceleration(t, e, de, mobility):
        force, _ = wall_force(t, e, de)
        if decoupled:  # Λ^-1 Λ_bd M^-1 (B e' + K e): the feedback through the block-diagonal Λ
            feedback = inertia_inv @ (damping @ de + stiffness @ e)
            return -mobility @ (block_diagonal_inertia_times(mobility, feedback) + force)
        drive = force if mode == 'hogan' else inertia @ (mobility @ force)
        return -inertia_inv @ (damping @ de + stiffness @ e + drive)

    h = PREDICTION_STEP_S
    steps = int(round(scenario.simulator['duration_s'] / h))
    times, errors, forces = np.arange(steps) * h, np.empty((steps, task.dimension)), np.empty(steps)
    for k in range(steps):
        errors[k], forces[k] = error, wall_force(k * h, error, error_rate)[1]
        t = k * h
        state = robot.state(q, dq)
        jacobian = state.jacobian[task.rows]
        mobility_factor = np.linalg.solve(state.mass_matrix, jacobian.T)
        mobility = jacobian @ mobility_factor  # Λ^-1, frozen over the step
        a1 = acceleration(t, error, error_rate, mobility)
        e2, de2 = error + 0.5 * h * error_rate, error_rate + 0.5 * h * a1
        a2 = acceleration(t + 0.5 * h, e2, de2, mobility)
        e3, de3 = error + 0.5 * h * de2, error_rate + 0.5 * h * a2
        a3 = acceleration(t + 0.5 * h, e3, de3, mobility)
        e4, de4 = error + h * de3, error_rate + h * a3
        a4 = acceleration(t + h, e4, de4, mobility)
        error_acceleration = (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
        # The joints: the task part of q'' from the task loop, the null-space part from the posture torque.
        posture = -posture_stiffness * (q - posture_q) - posture_damping * dq
        mobile_posture = np.linalg.solve(state.mass_matrix, posture)
        task_acceleration = task.desired(reference.sample_pose(t + 0.5 * h))[1] + error_acceleration
        qdd = mobility_factor @ np.linalg.solve(mobility, task_acceleration - state.jacobian_dot_velocity[task.rows]
                                                - jacobian @ mobile_posture) + mobile_posture
        error = error + h / 6.0 * (error_rate + 2.0 * de2 + 2.0 * de3 + de4)
        error_rate = error_rate + h * error_acceleration
        dq = dq + h * qdd
        q = q + h * dq
        # Hold the task part of q' to the task loop's x' (first-order steps would let J q' drift from it).
        task_rate = task.desired(reference.sample_pose(t + h))[0] + error_rate
        dq = dq + mobility_factor @ np.linalg.solve(mobility, task_rate - jacobian @ dq)
    return PredictedRun(times, errors, forces)
