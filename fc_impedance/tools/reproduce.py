"""fc-reproduce: run the paper's scenarios offline and write metrics.json, report.md, figures/*.png, series/*.npz.

The offline runner is the reference the ROS graph is compared against (issue 3) and the bags too (issue 4).
Scenarios run in parallel worker processes (one per core): each is an independent 10 s run.
"""

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from fc_impedance.analysis.metrics import compute_metrics, free_space_torque_agreement
from fc_impedance.tools.cli import default_config_dir, exits_cleanly, scenario_files
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario


def _run_one(path: str):
    """Worker: load, validate and run one scenario file; returns (name, TimeSeries, seconds)."""
    start = time.perf_counter()
    series = run_scenario(load_scenario(path))
    return series.name, series, time.perf_counter() - start


def run_all(paths, jobs: int, say=print) -> dict:
    """Run scenario files, ``jobs`` at a time; returns {name: TimeSeries} in the order of ``paths``."""
    for path in paths:  # validate everything before starting any work, so a typo fails in milliseconds
        load_scenario(path)
    results = {}
    if jobs <= 1 or len(paths) == 1:
        outputs = map(_run_one, map(str, paths))
        for name, series, seconds in outputs:
            say(f'  done  {name:<24} {series.t[-1] + series.t[1]:5.1f} s simulated in {seconds:5.2f} s')
            results[name] = series
    else:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context('fork')) as pool:
            for name, series, seconds in pool.map(_run_one, map(str, paths)):
                say(f'  done  {name:<24} {series.t[-1] + series.t[1]:5.1f} s simulated in {seconds:5.2f} s')
                results[name] = series
    return {path.stem: results[path.stem] for path in paths}


def comparison_extras(runs: dict) -> dict:
    """Cross-run figures of the paper's claims (free-space agreement of Hogan and force-cancel)."""
    extras = {}
    if 'case1_hogan' in runs and 'case1_force_cancel' in runs:
        extras['free_space_torque_agreement'] = free_space_torque_agreement(runs['case1_hogan'],
                                                                            runs['case1_force_cancel'])
    return extras


def parse_args(argv):
    parser = argparse.ArgumentParser(prog='fc-reproduce', description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=Path('runs/reproduce'), help='output directory (created)')
    parser.add_argument('--config-dir', type=Path, default=None, help='scenario directory (default: config/)')
    parser.add_argument('--scenario', action='append', dest='scenarios', metavar='NAME',
                        help='run only this scenario (file stem); repeatable')
    parser.add_argument('--jobs', type=int, default=min(3, os.cpu_count() or 1), help='parallel runs')
    parser.add_argument('--no-figures', action='store_true', help='skip the PNG figures (faster)')
    return parser.parse_args(argv)


@exits_cleanly
def main(argv=None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    paths = scenario_files(args.config_dir or default_config_dir(), args.scenarios)
    print(f'fc-reproduce: {len(paths)} scenario(s) from {paths[0].parent}, {args.jobs} job(s)')
    runs = run_all(paths, max(1, args.jobs))
    simulated = time.perf_counter() - start

    out = args.out
    (out / 'series').mkdir(parents=True, exist_ok=True)
    metrics = {name: compute_metrics(series) for name, series in runs.items()}
    extras = comparison_extras(runs)
    document = {**metrics, '_comparisons': extras} if extras else metrics
    (out / 'metrics.json').write_text(json.dumps(document, indent=2, sort_keys=True) + '\n')
    for name, series in runs.items():
        series.save_npz(out / 'series' / f'{name}.npz')

    figures = []
    if not args.no_figures:
        from fc_impedance.analysis.figures import write_figures  # matplotlib is slow to import: only when needed
        figures = write_figures(runs, out / 'figures')
    from fc_impedance.analysis.report import format_claims_table, write_report
    report = write_report(metrics, out / 'report.md', figures, extra=extras)
    total = time.perf_counter() - start
    print()
    print(format_claims_table(metrics, extra=extras))
    print()
    print(f'simulated {len(runs)} scenario(s) in {simulated:.2f} s (start-up included); '
          f'figures and report in {total - simulated:.2f} s; total {total:.2f} s')
    print(f'report: {report}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
