"""Sweep throughput: cases per minute of the serial loop and of Ray over the same cases, in one run, and Ray's
per-case overhead against a 10 s scenario's run time.

Every case is the paper's Case 1 force-cancel scenario, 10 s at 1 kHz, with its own target inertia (no prediction:
the runner alone). One process runs the serial loop (fc-sweep --serial's code) and Ray with every core in turn, so
that both see the same load, then Ray with one CPU; each timed pass comes after an untimed warm-up that loads the
modules (a Ray worker imports them on its first task). The machine is shared: compare the ratios printed by one
run, not figures of different runs.

    .venv/bin/python bench/bench_sweep.py [--cases 16] [--rounds 3] [--workers N]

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


def driver_cost_per_row(folder: Path, rows_count: int = 200) -> tuple:
    """Seconds the driver's table takes per finished row: (every row flushed alone, as when rows come more than
    FLUSH_S apart; rows_count rows in one flush, as when they come faster)."""
    import fc_impedance.tools.sweep_table as sweep_table
    spec = load_sweep_spec(spec_file(folder, 4, 'driver'))
    columns = row_columns(spec)
    execute(spec, folder / 'driver_out', serial=True, progress=False, say=lambda _: None)
    template = RowStore(folder / 'driver_out', columns).earlier_rows()[0]
    costs = []
    for flush_s in (0.0, 1e9):
        store = RowStore(folder / f'driver_cost_{len(costs)}', columns)
        store.open()
        saved, sweep_table.FLUSH_S = sweep_table.FLUSH_S, flush_s
        try:
            start = time.perf_counter()
            for k in range(rows_count):
                store.add({**template, 'case_hash': f'{k:020d}', 'case_index': k})
            store.flush()
            costs.append((time.perf_counter() - start) / rows_count)
        finally:
            sweep_table.FLUSH_S = saved
    return tuple(costs)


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
    parser.add_argument('--cases', type=int, default=16, help='cases per timed pass')
    parser.add_argument('--rounds', type=int, default=3, help='serial and Ray passes, taken in turn')
    parser.add_argument('--workers', type=int, default=len(os.sched_getaffinity(0)), help='Ray CPUs')
    args = parser.parse_args()
    from fc_impedance.tools.sweep_ray import RaySession
    rounds = []
    with tempfile.TemporaryDirectory(prefix='fc-sweep-bench-') as name:
        folder = Path(name)
        warm = spec_file(folder, args.workers, 'warm', first=0.3)
        timed(warm, folder / 'warm_serial', serial=True)
        with RaySession(workers=args.workers, temp_dir=folder / 'ray') as session:
            startup = session.startup_s
            timed(warm, folder / 'warm_ray', session=session)
            for k in range(args.rounds):  # in turn, so that both see the same load
                serial = timed(spec_file(folder, args.cases, f'serial{k}'), folder / f'serial{k}', serial=True)
                on_ray = timed(spec_file(folder, args.cases, f'ray{k}'), folder / f'ray{k}', session=session)
                rounds.append((serial, on_ray))
            round_trip = ray_round_trip()
        with RaySession(workers=1, temp_dir=folder / 'ray1') as session:
            timed(warm, folder / 'warm_ray1', session=session)
            one_wall, one_runs = timed(spec_file(folder, args.cases, 'one'), folder / 'one_out', session=session)
        alone, batched = driver_cost_per_row(folder)
    print(f'{args.cases} cases of case1_force_cancel (10 s at 1 kHz) per pass, {args.rounds} rounds; '
          f'{len(os.sched_getaffinity(0))} cores here, load average {os.getloadavg()[0]:.1f} at the end')
    print(f"{'round':<7}{'serial s':>10}{'cases/min':>11}{'Ray s':>9}{'cases/min':>11}{'Ray / serial':>14}"
          f"{'median case s, serial / Ray':>30}")
    ratios = []
    for k, ((serial_wall, serial_runs), (ray_wall, ray_runs)) in enumerate(rounds, 1):
        ratios.append(serial_wall / ray_wall)
        print(f'{k:<7}{serial_wall:>10.2f}{60 * args.cases / serial_wall:>11.1f}{ray_wall:>9.2f}'
              f'{60 * args.cases / ray_wall:>11.1f}{ratios[-1]:>13.2f}x'
              f'{statistics.median(serial_runs):>19.3f} / {statistics.median(ray_runs):.3f}')
    print(f'Ray ({args.workers} CPUs) / serial: median {statistics.median(ratios):.2f}x the cases per minute '
          f'(rounds {min(ratios):.2f}-{max(ratios):.2f}x; target >= 1.7x on 2 cores)')
    case_s = statistics.median(one_runs)
    overhead = (one_wall - sum(one_runs)) / args.cases
    print(f'Ray start-up (once per sweep, not in the passes): {startup:.1f} s')
    print(f'Ray overhead per case (1 CPU, {one_wall:.2f} s for cases that ran {sum(one_runs):.2f} s): '
          f'{1e3 * overhead:.1f} ms = {100 * overhead / case_s:.2f} % of the 10 s scenario\'s {case_s:.3f} s run '
          '(target <= 5 %)')
    limit = 60.0 / (batched + round_trip)
    print(f'driver per row: the table {1e3 * alone:.2f} ms flushed alone (rows >= 1 s apart) or {1e3 * batched:.3f} ms '
          f'batched; a task round trip {1e3 * round_trip:.2f} ms: one driver takes at most {limit:.0f} rows/min')
    print('on paper, N machines of 2 cores: cases/min = min(60 x cores / (case + overhead), the driver\'s limit)')
    for machines in (1, 2, 4, 8, 16, 32, 64, 128, 256):
        cores = 2 * machines
        rate = min(60 * cores / (case_s + overhead), limit)
        print(f'  {machines:>3} machine(s), {cores:>3} cores: {rate:>8.0f} cases/min; a 50 x 50 map in '
              f'{2500 / rate:6.2f} min')


if __name__ == '__main__':
    main()
