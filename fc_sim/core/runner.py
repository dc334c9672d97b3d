"""The offline closed loop: sample, command, hold, integrate. The ROS graph in lockstep does the same sequence.

At every sample t_k = k T: the simulator's state (q, q') and the wall force F(t_k) are measured, the reference is
sampled at t_k, the law computes tau_k (Hogan reads F(t_k); the sensorless laws ignore it), the effort limiter clips
it, the law's own state is advanced by T, and the plant integrates [t_k, t_k + T] with tau_k held.
"""

import numpy as np

from fc_impedance.analysis.timeseries import TimeSeries
from fc_impedance.core.laws import AdaptiveLaw
from fc_sim.core.plant import ArmPlant
from fc_sim.core.scenario import Scenario


def run_scenario(scenario: Scenario, progress=None, substeps: int | None = None) -> TimeSeries:
    """Run ``scenario`` to its end; ``progress(fraction)`` is called about 20 times. Raises DivergenceError."""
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
    h_hat = None
    if adaptive:
        z = np.array([law.basis.evaluate_list(t) for t in rows[:, 0]])
        h_hat = np.einsum('nb,nbi->ni', z, weights)
    return TimeSeries(scenario.name, law.mode, rows[:, 0].copy(), rows[:, 1:3].copy(), rows[:, 3:5].copy(),
                      rows[:, 5:7].copy(), rows[:, 7:9].copy(), rows[:, 9:11].copy(), rows[:, 11:13].copy(),
                      h_hat, weights, wall.position_x)
