"""What the target impedance itself predicts for the peak contact force of any arm: eq. (9) / (13) generalised.

With the model exact, Hogan's law makes the tool obey M e'' + B e' + K e = -F (eq. 9) and the force-cancel law
M e'' + B e' + K e = -M Λ(q)^-1 F (eq. 13 with the operational-space inertia Λ = (J D^-1 J^T)^-1 in place of D_x).
Against a wall of stiffness k_w (F = k_w max(0, depth) n at the task point), both are closed loops in the task
coordinates alone, except for the configuration in Λ(q). ``predict_peak_contact_force`` integrates that loop along
the scenario's reference (RK4, 1 ms: the fastest contact mode of the paper's arm and the Panda is about
230 rad/s) and carries q along with the dynamically consistent inverse,
q' = D^-1 J^T Λ x' (the joint motion the law's task force produces; the null-space posture torque is left out, so
for a redundant arm Λ is taken on that path). It knows nothing of the plant: a measured peak that differs from it
says the arm did not behave as the target impedance promises.
"""

import numpy as np

#: Integration step (s) of the prediction.
PREDICTION_STEP_S = 1.0e-3


def predict_peak_contact_force(scenario, mode: str | None = None) -> float:
    """Peak |F| (N) of the target closed loop against the scenario's wall, for ``mode`` hogan or force_cancel."""
    mode = scenario.controller['mode'] if mode is None else mode
    if mode not in ('hogan', 'force_cancel'):
        raise ValueError(f'the target impedance predicts the contact force of hogan and force_cancel, not {mode!r}')
    law = scenario.law('force_cancel')  # its model, task and impedance
    robot, task = law.robot, law.task
    reference = scenario.pose_reference()
    wall = scenario.plane_wall()
    q0, _ = scenario.initial_state()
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
    q = np.array(q0, dtype=float)
    k_w, c_w = wall.stiffness, wall.damping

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
        drive = force if mode == 'hogan' else inertia @ (mobility @ force)
        return -inertia_inv @ (damping @ de + stiffness @ e + drive)

    h = PREDICTION_STEP_S
    steps = int(round(scenario.simulator['duration_s'] / h))
    peak = 0.0
    for k in range(steps):
        t = k * h
        state = robot.state(q, np.zeros_like(q))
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
        sample = reference.sample_pose(t)
        desired_rate, _ = task.desired(sample)
        task_rate = desired_rate + error_rate
        q = q + h * (mobility_factor @ np.linalg.solve(mobility, task_rate))  # q' = D^-1 J^T Λ x'
        error = error + h / 6.0 * (error_rate + 2.0 * de2 + 2.0 * de3 + de4)
        error_rate = error_rate + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        peak = max(peak, wall_force(t + h, error, error_rate)[1])
    return float(peak)
