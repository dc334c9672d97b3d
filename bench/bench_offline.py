"""Offline benchmark: closed-loop steps/s of the runner per law, and wall time of the whole reproduction.

Prints medians over repeated runs in this one process (the machine is shared and noisy: compare ratios measured in
one run, not figures from different days). Also prints the plant-step convergence the timing depends on: the change
of each peak contact force when the RK4 step is halved (must stay < 0.1 %).

    .venv/bin/python bench/bench_offline.py [--repeats N]
"""

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from fc_impedance.analysis.metrics import compute_metrics  # noqa: E402
from fc_sim.core.runner import run_scenario  # noqa: E402
from fc_sim.core.scenario import load_scenario  # noqa: E402

SCENARIOS = ('case1_hogan', 'case1_force_cancel', 'case2_adaptive')


def median_time(function, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args()
    print(f'offline runner, median of {args.repeats} runs each (10 s scenario at 1 kHz control)')
    print(f"{'scenario':<22}{'substeps':>9}{'wall s':>9}{'steps/s':>11}{'peak N':>11}{'peak change, step/2':>22}")
    for name in SCENARIOS:
        scenario = load_scenario(ROOT / 'config' / f'{name}.yaml')
        substeps = scenario.simulator['physics_substeps']
        seconds = median_time(lambda scenario=scenario: run_scenario(scenario), args.repeats)
        peak = compute_metrics(run_scenario(scenario))['peak_contact_force_n']
        finer = compute_metrics(run_scenario(scenario, substeps=2 * substeps))['peak_contact_force_n']
        print(f'{name:<22}{substeps:>9}{seconds:>9.3f}{scenario.steps / seconds:>11.0f}{peak:>11.4f}'
              f'{abs(finer / peak - 1):>22.2e}')

    seven_joint_step_costs(args.repeats)

    reproduce = Path(sys.executable).with_name('fc-reproduce')
    command = [str(reproduce)] if reproduce.exists() else [sys.executable, '-m', 'fc_impedance.tools.reproduce']
    paper_scenarios = [argument for name in SCENARIOS for argument in ('--scenario', name)]  # not the Panda's
    for label, extra in (('without figures', ['--no-figures']), ('with figures', [])):
        times = []
        for _ in range(3):
            with tempfile.TemporaryDirectory() as out:
                start = time.perf_counter()
                subprocess.run([*command, *paper_scenarios, '--out', out, *extra], check=True,
                               stdout=subprocess.DEVNULL, cwd=ROOT)
                times.append(time.perf_counter() - start)
        print(f'fc-reproduce {label:<16} (3 scenarios, process start-up included): median '
              f'{statistics.median(times):.2f} s of 3 (min {min(times):.2f}, max {max(times):.2f})')


def seven_joint_step_costs(repeats, samples=2000):
    """Median cost (µs) of one 7-joint control step per law (the Panda scenarios' model, task pose) and of one
    builtin plant step (1 ms: 4 RK4 substeps of Pinocchio's ABA with the wall), at states along the Panda run."""
    print()
    print(f'7-joint step cost (panda_wall_*, task pose), median over {samples} states, best of {repeats} passes')
    base = load_scenario(ROOT / 'config' / 'panda_wall_force_cancel.yaml')
    series = run_scenario(base)
    rows = np.linspace(0, len(series.t) - 1, samples).astype(int)
    reference = base.pose_reference()
    for mode in ('hogan', 'force_cancel', 'adaptive'):
        scenario = load_scenario(ROOT / 'config' / f'panda_wall_{mode}.yaml')
        law, limiter = scenario.law(), scenario.effort_limiter()
        states = [(series.t[k], series.q[k], series.dq[k], reference.sample_pose(series.t[k]),
                   np.r_[series.wrench[k], np.zeros(3)]) for k in rows]
        best = math.inf
        for _ in range(repeats):
            costs = []
            for t, q, dq, sample, wrench in states:
                start = time.perf_counter()
                limiter.limit(law.torque(t, q, dq, sample, wrench), 1e-3)
                law.advance(1e-3)
                costs.append(time.perf_counter() - start)
            best = min(best, statistics.median(costs))
        print(f'  control step, {mode:<13} {best * 1e6:8.1f} µs (target < 50 µs)')
    plant = base.plant()
    best = math.inf
    for _ in range(repeats):
        costs = []
        for k in rows[:500]:
            plant.reset(series.q[k], series.dq[k])
            start = time.perf_counter()
            plant.step(series.torque[k], 1e-3)
            costs.append(time.perf_counter() - start)
        best = min(best, statistics.median(costs))
    print(f'  plant step (builtin, {base.simulator["physics_substeps"]} RK4 substeps) {best * 1e6:8.1f} µs')


if __name__ == '__main__':
    main()
