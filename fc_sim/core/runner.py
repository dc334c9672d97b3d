"""The offline closed loop: sample, command, hold, integrate. The ROS graph in lockstep runs the same sequence.

At every sample t_k = k T the plant's state (q, q') and its contact force F(t_k) are read, the trajectory gives the
reference for t_k (as the trajectory node would publish it), and the scenario's ``ImpedanceController`` answers it
with the same call the controller node makes for the messages of step k (Hogan reads F(t_k); the sensorless laws do
not). The plant then integrates [t_k, t_k + T] with the command held. One loop for every arm and engine: the
controller and the plant each carry their model's fast path.
"""

import math
from itertools import pairwise

import numpy as np

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.force_control import parse_target_schedule, scheduled_steps
from fc_impedance.core.stamps import step_stamp_ns
from fc_impedance.core.timeseries import TimeSeries


def run_scenario(scenario, progress=None, substeps: int | None = None, plant=None, engine: str | None = None,
                 controller=None) -> TimeSeries:
    """Run ``scenario`` to its end; ``progress(fraction)`` is called about 20 times. Raises DivergenceError.

    ``plant`` (any fc_sim.core.engine.Plant, at its initial state) replaces the scenario's engine, ``engine`` and
    ``substeps`` override the simulator's; ``controller`` replaces the scenario's ImpedanceController."""
    plant = plant if plant is not None else scenario.plant(engine, substeps)
    controller = controller if controller is not None else scenario.make_controller()
    trajectory = scenario.pose_reference()
    frame = scenario.trajectory['base_frame']
    rate = scenario.simulator['control_rate_hz']
    period = 1.0 / rate
    steps = scenario.steps
    joints = len(plant.joint_names)
    task = controller.laws['force_cancel'].task
    linear = min(task.dimension, 3)
    adaptive_law = controller.laws['adaptive'] if controller.mode == 'adaptive' else None
    rows = []  # per step t, q, q', the command, x_d, W as one flat run of floats: tables are made once, after the
    # loop, and no tuple is kept per step (kept tuples make the garbage collector walk a growing heap, 4 % of a run)
    keep = rows.extend
    records = [] if adaptive_law is not None else None  # per step: the adaptive law's weights (weight_record)
    report_every = max(1, steps // 20)
    make_reference, update = controller.make_reference, controller.update
    wants_wrench = controller.wants_wrench  # no mode switch offline
    pressing = presses(scenario)
    if pressing:  # the set-points by step, and the estimate of every step for the metrics
        schedule = list(target_schedule_steps(scenario))
        controller.estimate_wanted = True
        loop, targets, estimates, unknown = controller.force_loop, [], [], (math.nan,) * 3
    for k in range(steps):
        t = k * period
        q, dq, wrench = plant.sample()
        position, quaternion, velocity, acceleration = trajectory.sample_message(t)
        reference = make_reference(frame, position, quaternion, velocity, acceleration)
        if records is not None:
            records.append(adaptive_law.weight_record)  # the weights this command used
        if pressing:
            while schedule and schedule[0][0] == k:  # what the trajectory node publishes for this step
                _, ns, frame_id, values = schedule.pop(0)
                controller.on_target_wrench(ns, frame_id, values, 0.0)
        command = update(step_stamp_ns(k, rate), q, dq, reference, wrench if wants_wrench else None)
        if command is None:
            raise ConfigurationError(f'the controller gave no command for step {k} (t = {t:.6f} s) with every input '
                                     'at hand')
        efforts = command.efforts
        keep((t, *q, *dq, *efforts, *position, *wrench))
        if pressing:
            targets.append(tuple(loop.base_target()) if loop.engaged and not loop.releasing else unknown)
            estimates.append(command.estimate[:3] if command.estimate is not None else unknown)
        plant.step(efforts, period)
        if progress is not None and k % report_every == 0:
            progress(k / steps)
    if progress is not None:
        progress(1.0)
    widths = (1, joints, joints, joints, 3, 6)
    table = np.array(rows, dtype=float).reshape(steps, sum(widths))
    edges = np.cumsum((0, *widths)).tolist()
    t_all, q_all, dq_all, tau_all, xd_all, f_all = (table[:, start:end].copy() for start, end in pairwise(edges))
    t_all, xd_all, f_all = t_all[:, 0], xd_all[:, :linear], f_all[:, :linear]
    weights = None if records is None else np.frombuffer(b''.join(records)).reshape(
        steps, task.dimension, adaptive_law.basis.terms).transpose(0, 2, 1).copy()  # steps × terms × axes
    truth = scenario.plant_model()  # the tool as the plant moves it (the wall force is the plant's too)
    x_all = truth.tool_positions(q_all)[:, :linear]
    turned = orientation_errors(truth, q_all, trajectory.rotation) if task.has_orientation else None
    h_hat = adaptive_estimates(adaptive_law, t_all, weights) if weights is not None else None
    wall = scenario.plane_wall()
    return TimeSeries(scenario.name, controller.mode, t_all, q_all, dq_all, x_all, xd_all, f_all, tau_all, h_hat,
                      weights, wall.point[0] if np.allclose(wall.normal, (1.0, 0.0, 0.0)) else float('nan'),
                      wall_normal=tuple(wall.normal[:linear]), orientation_error=turned,
                      force_target=np.array(targets) if pressing else None,
                      force_estimate=np.array(estimates) if pressing else None)


def presses(scenario) -> bool:
    """True when the scenario uses force control (it starts pressing, calibrates, or schedules set-points)."""
    controller = scenario.controller
    return bool(controller['force_control.autostart'] or controller['calibration.at_start']
                or parse_target_schedule(scenario.trajectory['target_wrench.schedule']))


def target_schedule_steps(scenario):
    """(step k, stamp, frame_id, forces) of each scheduled set-point: the first step at or after its time, which
    the trajectory node publishes it for."""
    rate = scenario.simulator['control_rate_hz']
    frame_id = scenario.trajectory['target_wrench.frame_id']
    for k, values in scheduled_steps(scenario.trajectory['target_wrench.schedule'], rate):
        yield k, step_stamp_ns(k, rate), frame_id, values


def orientation_errors(model, q_all, rotation_desired) -> np.ndarray:
    """log(R(q_k) R_d^T) (rad, base-frame axes) per sample: how far the tool turned from the held orientation."""
    import pinocchio as pin  # only pose-task runs (a URDF model) carry an orientation
    return np.array([pin.log3(model.tool_pose(q)[1] @ rotation_desired.T) for q in q_all])


def adaptive_estimates(law, times, weights) -> np.ndarray:
    """ĥ(t_k) = Ŵ_k^T z(t_k) for the weights each command used (rows of ``weights``)."""
    z = np.array([law.basis.evaluate_list(t) for t in times])
    return np.einsum('nb,nbi->ni', z, weights)
