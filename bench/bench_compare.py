"""This checkout against another one (e.g. the main branch before a change), in one run: the commands users run.

    .venv/bin/python bench/bench_compare.py --baseline DIR [--trials 3] [--duration 10] [--skip-ros | --only-ros]

DIR is another checkout of the repository (``git worktree add DIR <commit>``); both run on this venv, each with its
own code first on PYTHONPATH. Trials of the two alternate, so a busy moment of this shared machine weighs on both
alike; the figures are medians and the ratio is this checkout's over the baseline's (above 1: faster for rates,
slower for times). Rows:
- ``fc-reproduce`` of the paper's three scenarios (``--no-figures``): wall seconds, process start-up included;
- the paper's offline loop (``run_scenario`` of each of the three): the median µs from one plant step to the next,
  the least of the trials;
- one 7-joint control step per law (the Panda scenarios' model and task): median µs over 2000 states;
- ``fc-bringup CONFIG``, ``fc-bringup CONFIG --record BAG`` and ``fc-bringup panda_wall_force_cancel.yaml --engine
  mujoco``: steps/s from the summary line the command prints.
DDS stays on loopback and on a domain of its own.
"""

import argparse
import os
import random
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PAPER = ('case1_hogan', 'case1_force_cancel', 'case2_adaptive')

STEP_COST = r'''
import math, statistics, sys, time
import numpy as np
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario
config = sys.argv[1]
base = load_scenario(f'{config}/panda_wall_force_cancel.yaml')
series = run_scenario(base)
reference = base.pose_reference()
rows = np.linspace(0, len(series.t) - 1, 2000).astype(int)
for mode in ('hogan', 'force_cancel', 'adaptive'):
    scenario = load_scenario(f'{config}/panda_wall_{mode}.yaml')
    if hasattr(scenario, 'task_law'):  # the API before the one controller core
        law, limiter = scenario.task_law(), scenario.joint_effort_limiter()
        limit = limiter.limit_array
    else:
        law, limiter = scenario.law(), scenario.effort_limiter()
        limit = limiter.limit
    states = [(series.t[k], series.q[k], series.dq[k], reference.sample_pose(series.t[k]),
               np.r_[series.wrench[k], np.zeros(3)]) for k in rows]
    best = math.inf
    for _ in range(3):
        costs = []
        for t, q, dq, sample, wrench in states:
            start = time.perf_counter()
            limit(law.torque(t, q, dq, sample, wrench), 1e-3)
            law.advance(1e-3)
            costs.append(time.perf_counter() - start)
        best = min(best, statistics.median(costs))
    print(mode, best * 1e6)
'''

#: The paper's offline loop: the median time from one plant step to the next in run_scenario (each step timed as the
#: run goes, so a moment the machine was busy is one slow step, not a slow run).
LOOP_STEP = r'''
import statistics, sys, time
from fc_sim.core import plant as plant_module
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario
stamps, step = [], plant_module.ArmPlant.step
def timed(self, *arguments):
    stamps.append(time.perf_counter_ns())
    return step(self, *arguments)
plant_module.ArmPlant.step = timed
for name in sys.argv[2:]:
    scenario = load_scenario(f'{sys.argv[1]}/{name}.yaml')
    best = float('inf')
    for _ in range(2):
        stamps.clear()
        run_scenario(scenario)
        best = min(best, statistics.median(b - a for a, b in zip(stamps, stamps[1:])) / 1000.0)
    print(name, best)
'''


def environment(tree: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
    return env


def reproduce_seconds(tree: Path) -> float:
    with tempfile.TemporaryDirectory(prefix='bench_compare_') as out:
        arguments = [argument for name in PAPER for argument in ('--scenario', name)]
        start = time.perf_counter()
        subprocess.run([str(BIN / 'fc-reproduce'), *arguments, '--no-figures', '--out', out], cwd=tree,
                       env=environment(tree), check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - start


def step_costs(tree: Path) -> dict:
    result = subprocess.run([sys.executable, '-c', STEP_COST, str(tree / 'config')], cwd=tree, env=environment(tree),
                            check=True, capture_output=True, text=True)
    return {mode: float(value) for mode, value in (line.split() for line in result.stdout.splitlines())}


def loop_steps(tree: Path) -> dict:
    result = subprocess.run([sys.executable, '-c', LOOP_STEP, str(tree / 'config'), *PAPER], cwd=tree,
                            env=environment(tree), check=True, capture_output=True, text=True)
    return {name: float(value) for name, value in (line.split() for line in result.stdout.splitlines())}


def bringup_rate(tree: Path, config: str, duration: float, *extra) -> float:
    with tempfile.TemporaryDirectory(prefix='bench_compare_') as out:
        extra = [str(Path(out) / 'bag') if argument == '{bag}' else argument for argument in extra]
        result = subprocess.run([str(BIN / 'fc-bringup'), str(tree / 'config' / config), '--duration', str(duration),
                                 '--log-level', 'warn', *extra], cwd=tree, env=environment(tree), check=True,
                                capture_output=True, text=True)
    match = re.search(r' at (\d+) steps/s', result.stdout)
    if match is None:
        raise SystemExit(f'no steps/s in the summary of fc-bringup {config} {" ".join(extra)}: {result.stdout}')
    return float(match.group(1))


def compare(label, measure, trees, trials, unit, higher_is_better):
    values = {tree: [] for tree in trees}
    for _ in range(trials):
        for tree in trees:
            values[tree].append(measure(tree))
    medians = [statistics.median(values[tree]) for tree in trees]
    ratio = medians[0] / medians[1]
    better = 'faster' if (ratio > 1.0) == higher_is_better else 'slower'
    print(f'  {label:46} {medians[0]:10.1f} {medians[1]:10.1f} {unit:8} ratio {ratio:5.3f} ({better}); trials '
          f'{[round(v, 1) for v in values[trees[0]]]} / {[round(v, 1) for v in values[trees[1]]]}', flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--baseline', type=Path, required=True, help='another checkout of the repository')
    parser.add_argument('--trials', type=int, default=3)
    parser.add_argument('--duration', type=float, default=10.0, help='simulated seconds of each fc-bringup run')
    parser.add_argument('--skip-ros', action='store_true', help='only the offline rows')
    parser.add_argument('--only-ros', action='store_true', help='only the fc-bringup rows (they spread the most)')
    args = parser.parse_args(argv)
    trees = (ROOT, args.baseline.resolve())
    load = os.getloadavg()
    print(f'bench_compare: {trees[0]} (this) against {trees[1]} (baseline), {args.trials} trial(s) each, '
          f'alternating; load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs')
    print(f'  {"":46} {"this":>10} {"baseline":>10}')
    if not args.only_ros:
        offline_rows(trees, args.trials)
    if not args.skip_ros:
        ros_rows(trees, args.trials, args.duration)
    return 0


def offline_rows(trees, trials: int) -> None:
    compare('fc-reproduce, the paper\'s 3 scenarios', reproduce_seconds, trees, trials, 's', False)
    loops = {tree: [] for tree in trees}
    for _ in range(trials):
        for tree in trees:
            loops[tree].append(loop_steps(tree))
    for name in PAPER:
        compare(f'offline loop step, {name}', lambda tree, name=name: min(run[name] for run in loops[tree]), trees,
                1, 'us', False)
    costs = {tree: [] for tree in trees}
    for _ in range(trials):
        for tree in trees:
            costs[tree].append(step_costs(tree))
    for mode in ('hogan', 'force_cancel', 'adaptive'):
        compare(f'7-joint control step, {mode}', lambda tree, mode=mode: statistics.median(
            run[mode] for run in costs[tree]), trees, 1, 'us', False)


def ros_rows(trees, trials: int, duration: float) -> None:
    for label, config, extra in (('fc-bringup case1_force_cancel', 'case1_force_cancel.yaml', ()),
                                 ('fc-bringup case1_force_cancel --record', 'case1_force_cancel.yaml',
                                  ('--record', '{bag}')),
                                 ('fc-bringup panda_wall_force_cancel --engine mujoco',
                                  'panda_wall_force_cancel.yaml', ('--engine', 'mujoco'))):
        compare(label, lambda tree, c=config, e=extra: bringup_rate(tree, c, duration, *e), trees, trials,
                'steps/s', True)


if __name__ == '__main__':
    sys.exit(main())
