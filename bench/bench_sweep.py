"""Sweep throughput: cases per minute of the serial loop and of Ray over the same cases, in one run, and Ray's
per-case overhead against a 10 s scenario's run time.

Every case is the paper's Case 1 force-cancel scenario, 10 s at 1 kHz, with its own target inertia (no prediction:
the runner alone). One process does, in order: the serial loop (fc-sweep --serial's code), Ray with every core, and
Ray with one CPU; each timed pass comes after an untimed warm-up that loads the modules (a Ray worker imports them
on its first task). The machine is shared: compare the ratios printed by one run, not figures of different runs.

    .venv/bin/python bench/bench_sweep.py [--cases 24] [--workers N]

Overhead per case = (wall time of the one-CPU Ray pass - the cases' own run times, measured inside the tasks) /
cases: submitting, scheduling, moving the payload and the row, and the driver's table. The projection for N machines
is that arithmetic on paper (cases/min = 60 x cores / (case time + overhead)), bounded by the driver's own time per
row (its table and a task's round trip, measured here).
"""

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import yaml  # noqa: E402

from fc_impedance.tools.sweep import execute  # noqa: E402
from fc_impedance.tools.sweep_case import row_columns  # noqa: E402
from fc_impedance.tools.sweep_spec import load_sweep_spec  # noqa: E402
from fc_impedance.tools.sweep_table import RowStore  # noqa: E402


def spec_file(folder: Path, cases: int, name: str, first: float = 0.1) -> Path:
    document = {'name': name, 'scenarios': ['case1_force_cancel'], 'predict': False,
                'vary': {'impedance_controller.impedance.inertia': {
                    'grid': {'start': first, 'stop': first + 0.1, 'num': cases}}}}
    path = folder / f'{name}.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


def timed(spec_path: Path, out: Path, **kwargs):
    spec = load_sweep_spec(spec_path)
    start = time.perf_counter()
    summary = execute(spec, out, progress=False, say=lambda _: None, **kwargs)
    wall = time.perf_counter() - start
    rows = summary['table'].to_pylist()
    assert summary['ran'] == len(spec.cases) and all(row['status'] == 'ok' for row in rows), 'a case failed'
    return wall, [row['runtime_s'] for row in rows]


def driver_cost_per_row(folder: Path, rows_count: int = 200) -> float:
    """Seconds the driver's table takes per finished row at worst: every row flushed alone (a part and a CSV line,
    fsync'ed), as when rows come more than FLUSH_S apart; faster rows share a flush."""
    import fc_impedance.tools.sweep_table as sweep_table
    spec = load_sweep_spec(spec_file(folder, 4, 'driver'))
    columns = row_columns(spec)
    execute(spec, folder / 'driver_out', serial=True, progress=False, say=lambda _: None)
    template = RowStore(folder / 'driver_out', columns).earlier_rows()[0]
    store = RowStore(folder / 'driver_cost', columns)
    store.open()
    flush_s, sweep_table.FLUSH_S = sweep_table.FLUSH_S, 0.0
    try:
        start = time.perf_counter()
        for k in range(rows_count):
            store.add({**template, 'case_hash': f'{k:020d}', 'case_index': k})
        return (time.perf_counter() - start) / rows_count
    finally:
        sweep_table.FLUSH_S = flush_s


def ray_round_trip(tasks: int = 400) -> float:
    """Seconds of the driver per task for tasks that do nothing (submit, wait, get): the most tasks per second one
    driver can hand out, whatever the cluster's size."""
    import ray

    @ray.remote
    def nothing(payload):
        return payload
    ray.get([nothing.remote(k) for k in range(20)])
    start = time.perf_counter()
    pending = [nothing.remote({'index': k}) for k in range(tasks)]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        ray.get(ready)
    return (time.perf_counter() - start) / tasks


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cases', type=int, default=24, help='cases per timed pass')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1, help='Ray CPUs of the parallel pass')
    args = parser.parse_args()
    from fc_impedance.tools.sweep_ray import RaySession
    with tempfile.TemporaryDirectory(prefix='fc-sweep-bench-') as name:
        folder = Path(name)
        warm = spec_file(folder, args.workers, 'warm', first=0.3)
        timed(warm, folder / 'warm_serial', serial=True)
        serial_wall, serial_runs = timed(spec_file(folder, args.cases, 'serial'), folder / 'serial', serial=True)
        with RaySession(workers=args.workers, temp_dir=folder / 'ray') as session:
            startup = session.startup_s
            timed(warm, folder / 'warm_ray', session=session)
            ray_wall, ray_runs = timed(spec_file(folder, args.cases, 'ray'), folder / 'ray_out', session=session)
            round_trip = ray_round_trip()
        with RaySession(workers=1, temp_dir=folder / 'ray1') as session:
            timed(warm, folder / 'warm_ray1', session=session)
            one_wall, one_runs = timed(spec_file(folder, args.cases, 'one'), folder / 'one_out', session=session)
        driver = driver_cost_per_row(folder)
    case_s = statistics.median(serial_runs)
    serial_rate, ray_rate = 60 * args.cases / serial_wall, 60 * args.cases / ray_wall
    overhead = (one_wall - sum(one_runs)) / args.cases
    print(f'{args.cases} cases of case1_force_cancel (10 s at 1 kHz) per pass; {os.cpu_count()} cores here')
    print(f"{'pass':<28}{'wall s':>9}{'cases/min':>11}{'median case s':>15}")
    print(f"{'serial loop':<28}{serial_wall:>9.2f}{serial_rate:>11.1f}{case_s:>15.3f}")
    print(f"{f'Ray, {args.workers} CPUs':<28}{ray_wall:>9.2f}{ray_rate:>11.1f}{statistics.median(ray_runs):>15.3f}")
    print(f"{'Ray, 1 CPU':<28}{one_wall:>9.2f}{60 * args.cases / one_wall:>11.1f}"
          f"{statistics.median(one_runs):>15.3f}")
    print(f'Ray / serial: {ray_rate / serial_rate:.2f}x the cases per minute (target >= 1.7x on 2 cores)')
    print(f'Ray start-up (once per sweep, not in the passes): {startup:.1f} s')
    print(f'Ray overhead per case: {1e3 * overhead:.1f} ms = {100 * overhead / case_s:.2f} % of a 10 s scenario\'s '
          f'{case_s:.3f} s run (target <= 5 %)')
    limit = 60.0 / (driver + round_trip)
    print(f'driver per row: {1e3 * driver:.2f} ms for the table (each row flushed alone), {1e3 * round_trip:.2f} ms '
          f'for a task round trip: at most {limit:.0f} rows/min from one driver')
    print('on paper, N machines of 2 cores: cases/min = min(60 x cores / (case + overhead), the driver\'s limit)')
    for machines in (1, 2, 4, 8, 16, 32, 64, 128):
        cores = 2 * machines
        rate = min(60 * cores / (case_s + overhead), limit)
        print(f'  {machines:>3} machine(s), {cores:>3} cores: {rate:>8.0f} cases/min; a 50 x 50 map in '
              f'{2500 / rate:6.2f} min')


if __name__ == '__main__':
    main()
