"""fc-sweep: run every case of a sweep SPEC (a grid, a list, random draws) as Ray tasks and tabulate them.

    fc-sweep SPEC.yaml --out DIR [--address ADDRESS] [--workers N] [--serial] [--no-figures]

Without --address, Ray starts on this machine (all cores, loopback only) and stops at the end; --address auto,
HOST:PORT or ray://HOST:10001 joins a running cluster. --serial runs the cases one after the other in this process.
DIR receives rows.parquet and rows.csv (one row per case, kept as cases finish), report.md and figures/. Running
the same SPEC into the same DIR again runs only the cases not finished yet.
"""

import argparse
import shutil
import sys
import tempfile
import time
from collections import Counter
from contextlib import ExitStack
from pathlib import Path

from fc_impedance.tools.cli import UsageError, exits_cleanly
from fc_impedance.tools.sweep_case import STATUSES, row_columns, run_case
from fc_impedance.tools.sweep_spec import load_sweep_spec
from fc_impedance.tools.sweep_table import RowStore


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad arguments as one line (through exits_cleanly), exit 2."""

    def error(self, message):
        raise UsageError(message)


def parse_args(argv):
    parser = _Parser(prog='fc-sweep', description=__doc__.splitlines()[0])
    parser.add_argument('spec', type=Path, metavar='SPEC.yaml', help='the sweep SPEC (see docs/sweeps.md)')
    parser.add_argument('--out', type=Path, required=True, help='output folder (created; reused to resume)')
    parser.add_argument('--address', default=None,
                        help='join this Ray cluster (auto, HOST:PORT or ray://HOST:10001); default: start Ray here')
    parser.add_argument('--workers', type=int, default=None,
                        help='local: Ray CPUs (default: every core); cluster: most tasks in flight')
    parser.add_argument('--serial', action='store_true', help='no Ray: run the cases one by one in this process')
    parser.add_argument('--no-figures', action='store_true', help='skip figures/ and report.md')
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f'--workers must be >= 1, got {args.workers}')
    if args.serial and args.address:
        raise UsageError('--serial runs in this process: it takes no --address')
    return args


class Progress:
    """The progress bar (tqdm): cases done, the outcomes that are not ok, time left."""

    def __init__(self, total: int, enabled: bool = True):
        from tqdm import tqdm
        self.counts = Counter()
        self.bar = tqdm(total=total, unit='case', desc='fc-sweep', file=sys.stderr, disable=not enabled,
                        mininterval=0.5, dynamic_ncols=True)

    def update(self, row) -> None:
        self.counts[row['status']] += 1
        self.bar.set_postfix_str(', '.join(f'{status} {self.counts[status]}' for status in STATUSES[1:]
                                           if self.counts[status]), refresh=False)
        self.bar.update(1)

    def close(self):
        self.bar.close()


def execute(spec, out: Path, address=None, workers=None, serial=False, progress=True, say=print,
            temp_dir: Path | None = None, session=None) -> dict:
    """Run the SPEC's unfinished cases into ``out``; returns a summary dict (the table included).

    ``session``: a RaySession already open (tests share one); else one is opened here unless ``serial`` (before
    anything is written: a cluster that cannot be joined leaves ``out`` as it was). The cases' own files go to a
    scratch folder on this machine that goes when the sweep ends (Ray's temp folder when Ray runs here, DIR/.cases
    when serial)."""
    columns = row_columns(spec)
    store = RowStore(out, columns)
    order = {case.case_hash: case.index for case in spec.cases}
    finished = store.finished(order)
    todo = [case.payload(spec) for case in spec.cases if case.case_hash not in finished]
    summary = {'cases': len(spec.cases), 'skipped': len(finished), 'to_run': len(todo), 'ran': 0,
               'startup_s': 0.0, 'complete': False}
    with ExitStack() as stack:
        if not serial and todo and session is None:
            from fc_impedance.tools.sweep_ray import RaySession
            if address is None and temp_dir is None:  # Ray's sockets and logs, removed with the session
                temp_dir = Path(tempfile.mkdtemp(prefix='fc-sweep-ray-'))
                stack.callback(shutil.rmtree, temp_dir, ignore_errors=True)
            session = stack.enter_context(RaySession(address, workers, None if address else temp_dir))
            summary['startup_s'] = session.startup_s
            workers = None  # the session's own: CPUs here, or the cap on a cluster
        store.open()
        scratch = None
        if session is not None and session.address is None and session.temp_dir is not None:
            scratch = Path(session.temp_dir) / 'cases'
        elif serial and todo:  # in DIR: what a killed run leaves there, the next one removes
            scratch = out / '.cases'
            shutil.rmtree(scratch, ignore_errors=True)
            stack.callback(shutil.rmtree, scratch, ignore_errors=True)
        if scratch is not None:
            scratch.mkdir(parents=True, exist_ok=True)
            todo = [{**payload, 'scratch': str(scratch)} for payload in todo]
        if spec.path != (out / 'spec.yaml').resolve():
            shutil.copyfile(spec.path, out / 'spec.yaml')
        backend = 'serial' if serial else ('Ray at ' + address if address else 'Ray on this machine')
        say(f'fc-sweep: {spec.name}: {len(spec.cases)} case(s), {len(finished)} finished earlier, {len(todo)} to '
            f'run ({backend})')
        bar = Progress(len(todo), enabled=progress)
        start = time.perf_counter()

        def on_row(row):
            store.add(row)
            bar.update(row)
            summary['ran'] += 1

        try:
            if serial:
                for payload in todo:
                    on_row(run_case(payload, columns))
            elif todo:
                session.run(todo, columns, on_row, in_flight=workers)
            summary['complete'] = True
        except KeyboardInterrupt:
            say(f"fc-sweep: interrupted after {summary['ran']} of {len(todo)} case(s); what finished is kept in "
                f'{out}, and the same command runs the rest')
            raise
        finally:
            bar.close()
            summary['wall_s'] = time.perf_counter() - start
            table = store.fold(order)
            summary.update(table=table, stale=store.stale_count,
                           statuses=Counter(table.column('status').to_pylist()))
    return summary


@exits_cleanly
def main(argv=None) -> int:
    args = parse_args(argv)
    spec = load_sweep_spec(args.spec)
    summary = execute(spec, args.out, args.address, args.workers, args.serial)
    table = summary['table']
    statuses = ', '.join(f'{status} {summary["statuses"][status]}' for status in STATUSES
                         if summary['statuses'][status])
    rate = f", {60.0 * summary['ran'] / summary['wall_s']:.1f} cases/min" if summary['ran'] and summary['wall_s'] \
        else ''
    start = f", after {summary['startup_s']:.1f} s to start Ray" if summary['startup_s'] else ''
    print(f"fc-sweep: {table.num_rows} row(s) in {args.out / 'rows.parquet'} and rows.csv ({statuses}); ran "
          f"{summary['ran']} in {summary['wall_s']:.1f} s{rate}{start}")
    if summary['stale']:
        print(f"fc-sweep: {summary['stale']} row(s) of other cases or code kept aside in stale_rows.jsonl")
    if not args.no_figures:
        from fc_impedance.analysis.sweep_report import write_sweep_report
        report = write_sweep_report(spec, table, args.out)
        print(f'report: {report}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
