"""fc-reproduce: run the paper's scenarios offline and write metrics.json, report.md, figures/*.png, series/*.npz.

The offline runner is the reference the ROS graph and its bags are compared against.
Scenarios run in parallel worker processes (one per core), each an independent run. Scenarios longer than one period
of the reference (the ``*_long`` ones) also get their figures per period (metrics ``periods``, a figure, a table).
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
from fc_sim.core.engine import ENGINES
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario


def _run_one(job):
    """Worker: run one scenario (loaded and validated by run_all); returns (name, TimeSeries, seconds, prediction)."""
    scenario, engine = job
    start = time.perf_counter()
    series = run_scenario(scenario, engine=engine)
    return series.name, series, time.perf_counter() - start, predicted_peak(scenario)


def predicted_peak(scenario) -> float | None:
    """The target impedance's own prediction of the peak contact force (hogan, force_cancel; else None).

    The paper's closed-form arm: the quasi-static prediction of fc_impedance.analysis.inertia_tuning (within 0.01 %
    of the simulated peak); any URDF arm: the integrated closed loop of eq. 9 / 13 (analysis.contact_prediction)."""
    mode = scenario.controller['mode']
    if mode not in ('hogan', 'force_cancel'):
        return None
    if scenario.uses_urdf:
        from fc_impedance.analysis.contact_prediction import predict_peak_contact_force
        return predict_peak_contact_force(scenario)
    from fc_impedance.analysis.inertia_tuning import predict_for_scenario
    prediction = predict_for_scenario(scenario)
    return prediction.hogan_n if mode == 'hogan' else prediction.force_n


def period_for_metrics(scenario) -> float | None:
    """The reference's period when the run lasts more than one of them (metrics.json then gets ``periods``)."""
    return scenario.reference_period if scenario.whole_periods > 1 else None


def run_all(paths, jobs: int, say=print, engine: str | None = None, predictions: dict | None = None,
            scenarios: dict | None = None) -> dict:
    """Run scenario files, ``jobs`` at a time; returns {name: TimeSeries} in the order of ``paths``.

    ``engine`` overrides each scenario's simulator engine; ``predictions`` (a dict) receives the predicted peaks,
    ``scenarios`` (a dict) the loaded Scenarios by name."""
    # Validate everything before starting any work, so a typo fails in milliseconds; the runs take these Scenarios
    # (a worker process gets a copy), so each file is loaded and validated once.
    loaded = {path.stem: load_scenario(path) for path in paths}
    if scenarios is not None:
        scenarios.update(loaded)
    results = {}
    predictions = {} if predictions is None else predictions
    jobs_list = [(loaded[path.stem], engine) for path in paths]
    if jobs <= 1 or len(paths) == 1:
        outputs = map(_run_one, jobs_list)
        for name, series, seconds, predicted in outputs:
            say(f'  done  {name:<24} {series.t[-1] + series.t[1]:5.1f} s simulated in {seconds:5.2f} s')
            results[name], predictions[name] = series, predicted
    else:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context('fork')) as pool:
            for name, series, seconds, predicted in pool.map(_run_one, jobs_list):
                say(f'  done  {name:<24} {series.t[-1] + series.t[1]:5.1f} s simulated in {seconds:5.2f} s')
                results[name], predictions[name] = series, predicted
    return {path.stem: results[path.stem] for path in paths}


def comparison_extras(runs: dict) -> dict:
    """Cross-run figures of the paper's claims (free-space agreement of Hogan and force-cancel)."""
    extras = {}
    if 'case1_hogan' in runs and 'case1_force_cancel' in runs:
        extras['free_space_torque_agreement'] = free_space_torque_agreement(runs['case1_hogan'],
                                                                            runs['case1_force_cancel'])
    return extras


def default_jobs(runs: int) -> int:
    """One process per run, at most twice the CPUs. The runs differ in length (the adaptive law costs more a step
    than the others, a URDF arm several times more than the paper's): with a process per core, one core idles at the
    end while the other finishes the longest run; with more processes the OS shares both among the runs still going
    (the paper's three on two cores: 2.0 s against 2.2 s, process start-up included)."""
    return max(1, min(runs, 2 * (os.cpu_count() or 1)))


def parse_args(argv):
    parser = argparse.ArgumentParser(prog='fc-reproduce', description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=Path('runs/reproduce'), help='output directory (created)')
    parser.add_argument('--config-dir', type=Path, default=None, help='scenario directory (default: config/)')
    parser.add_argument('--scenario', action='append', dest='scenarios', metavar='NAME',
                        help='run only this scenario (file stem); repeatable')
    parser.add_argument('--long', action='store_true',
                        help='with every scenario, also the long runs (*_long.yaml: tens of periods, minutes each)')
    parser.add_argument('--jobs', type=int, default=None,
                        help='parallel runs (default: one process per scenario, at most twice the CPUs)')
    parser.add_argument('--no-figures', action='store_true', help='skip the PNG figures (faster)')
    parser.add_argument('--engine', choices=ENGINES, default=None,
                        help="plant engine for every scenario (default: each scenario's simulator engine)")
    return parser.parse_args(argv)


@exits_cleanly
def main(argv=None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    paths = scenario_files(args.config_dir or default_config_dir(), args.scenarios, args.long)
    jobs = default_jobs(len(paths)) if args.jobs is None else max(1, args.jobs)
    print(f'fc-reproduce: {len(paths)} scenario(s) from {paths[0].parent}, {jobs} job(s)')
    predictions, scenarios = {}, {}
    runs = run_all(paths, jobs, engine=args.engine, predictions=predictions, scenarios=scenarios)
    simulated = time.perf_counter() - start

    out = args.out
    (out / 'series').mkdir(parents=True, exist_ok=True)
    metrics = {name: compute_metrics(series, period_for_metrics(scenarios[name])) for name, series in runs.items()}
    for name, values in metrics.items():
        values['engine'] = args.engine or scenarios[name].simulator['engine']
        if predictions.get(name) is not None:
            values['predicted_peak_contact_force_n'] = predictions[name]
    extras = comparison_extras(runs)
    document = {**metrics, '_comparisons': extras} if extras else metrics
    (out / 'metrics.json').write_text(json.dumps(document, indent=2, sort_keys=True) + '\n')
    for name, series in runs.items():
        series.save_npz(out / 'series' / f'{name}.npz')

    figures = []
    if not args.no_figures:
        from fc_impedance.analysis.figures import write_figures  # matplotlib is slow to import: only when needed
        periods = {name: values['periods'] for name, values in metrics.items() if 'periods' in values}
        figures = write_figures(runs, out / 'figures', predictions, periods)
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
