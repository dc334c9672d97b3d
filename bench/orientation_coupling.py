"""The Panda's force-cancel scenario with the law's feedback coupled (eq. 12 as written) and decoupled (block-diagonal
Λ): the tool's tilt, the contact force, the free-space error, and the free-space error modes at the start posture.

    PYTHONPATH=. python bench/orientation_coupling.py [scenario]

The modes are the eigenvalues of [[0, I], [-P M^-1 K, -P M^-1 B]] with P = I (full) or Λ^-1 Λ_bd (decoupled).
"""

import sys
import time
from pathlib import Path

import numpy as np

from fc_impedance.analysis.contact_prediction import predict_closed_loop
from fc_impedance.analysis.metrics import compute_metrics
from fc_impedance.core.task_space import block_diagonal_inertia_times
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def slowest_mode(scenario, coupling):
    """(slowest eigenvalue, smallest damping ratio) of the free-space error dynamics at the initial posture."""
    law = scenario.law()
    q0, _ = scenario.initial_state()
    state = law.robot.state(q0, np.zeros_like(q0))
    jacobian = state.jacobian[law.task.rows]
    mobility = jacobian @ np.linalg.solve(state.mass_matrix, jacobian.T)
    size = law.task.dimension
    coupling_matrix = np.eye(size) if coupling == 'full' else mobility @ block_diagonal_inertia_times(mobility,
                                                                                                     np.eye(size))
    impedance = law.impedance
    system = np.block([[np.zeros((size, size)), np.eye(size)],
                       [-coupling_matrix @ impedance.inertia_inv_stiffness,
                        -coupling_matrix @ impedance.inertia_inv_damping]])
    poles = np.linalg.eigvals(system)
    slowest = poles[np.argmax(poles.real)]
    return slowest, float(np.min(-poles.real / np.abs(poles)))


def torque_cost_us(scenario, states=200, passes=5) -> float:
    """The law's torque() per call (µs), best of ``passes`` over ``states`` states near the start."""
    law, sample = scenario.law(), scenario.pose_reference().sample_pose(0.5)
    q0, _ = scenario.initial_state()
    rng = np.random.default_rng(1)
    pairs = [(q0 + rng.normal(scale=0.1, size=q0.size), rng.normal(scale=0.3, size=q0.size)) for _ in range(states)]
    best = float('inf')
    for _ in range(passes):
        start = time.perf_counter_ns()
        for q, dq in pairs:
            law.torque(0.5, q, dq, sample)
        best = min(best, (time.perf_counter_ns() - start) / states / 1e3)
    return best


def main(name='panda_wall_force_cancel'):
    print(f'{name}: force-cancel feedback coupling (builtin plant)')
    print('| coupling | peak N (predicted) | free-space RMS mm | tilt: largest / in contact / at the peak, deg | '
          'slowest free-space mode, 1/s (damping ratio) | torque() µs |')
    print('|---|---|---|---|---|---|')
    for coupling in ('full', 'decoupled'):
        scenario = load_scenario(ROOT / 'config' / f'{name}.yaml')
        scenario.controller['force_cancel.coupling'] = coupling
        series = run_scenario(scenario)
        metrics = compute_metrics(series)
        tilt = np.degrees(np.linalg.norm(series.orientation_error, axis=1))
        contact = series.normal_force > 0.0
        peak = int(np.argmax(series.normal_force))
        pole, ratio = slowest_mode(scenario, coupling)
        predicted = predict_closed_loop(scenario).peak_contact_force_n
        largest = f'{tilt.max():.3f} (t = {series.t[np.argmax(tilt)]:.3f} s)'
        print(f"| {coupling} | {metrics['peak_contact_force_n']:.3f} ({predicted:.3f}) | "
              f"{metrics['free_space_rms_error_m'] * 1e3:.4f} | {largest} / {tilt[contact].max():.3f} / "
              f'{tilt[peak]:.4f} | {pole.real:.2f} {pole.imag:+.2f}j ({ratio:.2f}) | {torque_cost_us(scenario):.1f} |')


if __name__ == '__main__':
    main(*sys.argv[1:])
