"""The offline closed loop: sample, command, hold, integrate. The ROS graph in lockstep does the same sequence.

At every sample t_k = k T: the simulator's state (q, q') and the wall force F(t_k) are measured, the reference is
sampled at t_k, the law computes tau_k (Hogan reads F(t_k); the sensorless laws ignore it), the effort limiter clips
it, the law's own state is advanced by T, and the plant integrates [t_k, t_k + T] with tau_k held.
"""

import numpy as np
import pinocchio as pin

from fc_impedance.analysis.timeseries import TimeSeries
from fc_impedance.core.laws import AdaptiveLaw
from fc_sim.core.plant import ArmPlant
from fc_sim.core.scenario import Scenario


def run_scenario(scenario: Scenario, progress=None, substeps: int | None = None, plant=None,
                 engine: str | None = None) -> TimeSeries:
    """Run ``scenario`` to its end; ``progress(fraction)`` is called about 20 times. Raises DivergenceError.

    The paper's closed-form arm on the builtin engine takes the plain-float fast path; everything else (a URDF, the
    mujoco engine, or a ``plant`` passed in: any fc_sim.core.engine.Plant) runs the generic loop over arrays."""
    engine = scenario.simulator['engine'] if engine is None else engine
    if plant is not None or scenario.uses_urdf or engine != 'builtin':
        return run_with_plant(scenario, plant if plant is not None else scenario.plant(engine, substeps), progress)
    law = scenario.law()
    limiter = scenario.effort_limiter()
    reference = scenario.reference()
    arm_kinematics = scenario.plant_arm()
    wall = scenario.wall()
    q0, dq0 = scenario.initial_state()
    plant = ArmPlant(arm_kinematics, wall, q0, dq0, scenario.simulator['max_joint_speed'])
    period = scenario.control_period
    substeps = substeps or scenario.simulator['physics_substeps']
    steps = scenario.steps
    adaptive = isinstance(law, AdaptiveLaw)
    rows = np.empty((steps, 15))
    weights = np.empty((steps, law.basis.terms, 2)) if adaptive else None
    sample_reference = reference.sample_scalars
    kinematics = arm_kinematics.kinematics_scalars
    torque_of = law.torque_scalars
    report_every = max(1, steps // 20)
    for k in range(steps):
        t = k * period
        q1, q2, dq1, dq2 = plant.q1, plant.q2, plant.dq1, plant.dq2
        x, y, j11, j12, *_ = kinematics(q1, q2, dq1, dq2)
        fx = wall.force_scalars(x, j11 * dq1 + j12 * dq2)
        ref = sample_reference(t)
        if adaptive:
            weights[k, :, 0], weights[k, :, 1] = law.weight_columns  # the weights this command used
        tau1, tau2 = limiter.limit(*torque_of(t, q1, q2, dq1, dq2, ref, fx, 0.0), period)
        law.advance(period)
        rows[k] = (t, q1, q2, dq1, dq2, x, y, ref[0], ref[1], fx, 0.0, tau1, tau2, 0.0, 0.0)
        plant.step(tau1, tau2, period, substeps)
        if progress is not None and k % report_every == 0:
            progress(k / steps)
    if progress is not None:
        progress(1.0)
    h_hat = adaptive_estimates(law, rows[:, 0], weights) if adaptive else None
    return TimeSeries(scenario.name, law.mode, rows[:, 0].copy(), rows[:, 1:3].copy(), rows[:, 3:5].copy(),
                      rows[:, 5:7].copy(), rows[:, 7:9].copy(), rows[:, 9:11].copy(), rows[:, 11:13].copy(),
                      h_hat, weights, wall.position_x)


def run_with_plant(scenario: Scenario, plant, progress=None) -> TimeSeries:
    """The same loop over any Plant, with the task-space law of the controller's model (or, for the paper's
    closed-form controller, its 2-link law on the plant's arrays)."""
    period = scenario.control_period
    steps = scenario.steps
    wall = scenario.plane_wall()
    if scenario.uses_urdf:
        law = scenario.task_law()
        limiter = scenario.joint_effort_limiter()
        reference = scenario.pose_reference()
        linear = 2 if law.task.name == 'planar_xy' else 3
        robot = law.robot
        # The tool's true orientation (the plant's model, as the wall force is the plant's) against R_d.
        truth = scenario.plant_robot() if law.task.has_orientation else None

        def command(t, q, dq, force):
            sample = reference.sample_pose(t)
            position = robot.tool_pose(q)[0]
            tau = limiter.limit_array(law.torque(t, q, dq, sample, force), period)
            turned = None if truth is None else pin.log3(truth.tool_pose(q)[1] @ sample.rotation.T)
            return tau, position[:linear], sample.position[:linear], turned
        columns = law.task.dimension
    else:  # the paper's closed-form law against another engine
        law = scenario.law()
        two_link_limiter = scenario.effort_limiter()
        planar = scenario.reference()
        arm = scenario.controller_arm()
        linear = 2

        def command(t, q, dq, force):
            ref = planar.sample_scalars(t)
            tau = two_link_limiter.limit(*law.torque_scalars(t, q[0], q[1], dq[0], dq[1], ref, force[0], force[1]),
                                         period)
            return np.array(tau), arm.forward_kinematics(q), np.array(ref[:2]), None
        columns = 2
        truth = None
    adaptive = law.mode == 'adaptive'
    joints = len(plant.joint_names)
    t_all = np.empty(steps)
    q_all, dq_all, tau_all = (np.empty((steps, joints)) for _ in range(3))
    x_all, xd_all, f_all = (np.empty((steps, linear)) for _ in range(3))
    weights = np.empty((steps, law.basis.terms, columns)) if adaptive else None
    orientation_all = np.empty((steps, 3)) if truth is not None else None
    report_every = max(1, steps // 20)
    for k in range(steps):
        t = k * period
        q, dq = plant.position, plant.velocity
        force = plant.contact_wrench()  # with a contact_offset the force has a moment about the tool origin
        if adaptive:
            weights[k] = law.weights
        tau, x, x_d, turned = command(t, q, dq, force)
        law.advance(period)
        t_all[k], q_all[k], dq_all[k], tau_all[k] = t, q, dq, tau
        x_all[k], xd_all[k], f_all[k] = x, x_d, force[:linear]
        if turned is not None:
            orientation_all[k] = turned
        plant.step(tau, period)
        if progress is not None and k % report_every == 0:
            progress(k / steps)
    if progress is not None:
        progress(1.0)
    h_hat = adaptive_estimates(law, t_all, weights) if adaptive else None
    return TimeSeries(scenario.name, law.mode, t_all, q_all, dq_all, x_all, xd_all, f_all, tau_all, h_hat, weights,
                      wall.point[0] if np.allclose(wall.normal, (1.0, 0.0, 0.0)) else float('nan'),
                      wall_normal=tuple(wall.normal[:linear]), orientation_error=orientation_all)


def adaptive_estimates(law, times, weights) -> np.ndarray:
    """ĥ(t_k) = Ŵ_k^T z(t_k) for the weights each command used (rows of ``weights``)."""
    z = np.array([law.basis.evaluate_list(t) for t in times])
    return np.einsum('nb,nbi->ni', z, weights)
