"""The sweep's table on disk: rows kept as cases finish, read back to resume, one Parquet file and one CSV at the end.

While a sweep runs, finished rows go to ``DIR/parts/part-<n>.parquet`` (each written to a temporary name and renamed,
so a part is whole or absent) and are appended to ``DIR/rows.csv``, at most FLUSH_S apart. When the sweep ends,
finishes or not, the parts are folded into ``DIR/rows.parquet`` (one row per case of the SPEC, in case order) and
the CSV is rewritten from it. A sweep killed outright leaves its parts; the next run reads them.
"""

import json
import os
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

#: Longest time (s) a finished row waits in memory before it is on disk.
FLUSH_S = 1.0
ARROW_TYPES = {'int': pa.int64(), 'float': pa.float64(), 'str': pa.string(), 'bool': pa.bool_(), 'json': pa.string()}
#: Statuses a resumed sweep does not run again (an ``error`` row is a bug's trace: it runs again).
FINISHED = ('ok', 'diverged', 'unstable', 'refused')


def schema_of(columns) -> pa.Schema:
    return pa.schema([pa.field(name, ARROW_TYPES[kind]) for name, kind in columns])


def to_table(rows, columns) -> pa.Table:
    """Rows (dicts) as an Arrow table of the SPEC's schema; json columns as JSON text."""
    data = {}
    for name, kind in columns:
        values = [row.get(name) for row in rows]
        if kind == 'json':
            values = [None if value is None else json.dumps(value) for value in values]
        data[name] = values
    return pa.Table.from_pydict(data, schema=schema_of(columns))


def _write_atomic(path: Path, write) -> None:
    temporary = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    write(temporary)
    os.replace(temporary, path)


class RowStore:
    """Rows of one output folder: finished ones from earlier runs, and the new ones as they come."""

    def __init__(self, out: Path, columns):
        self.out = Path(out)
        self.columns = list(columns)
        self.schema = schema_of(self.columns)
        self.parts = self.out / 'parts'
        self.table_path = self.out / 'rows.parquet'
        self.csv_path = self.out / 'rows.csv'
        self.stale_path = self.out / 'stale_rows.jsonl'
        self.stale_count = 0
        self.pending = []
        self.last_flush = time.monotonic()
        self._next_part = 1 + max((int(p.stem.split('-')[1]) for p in self.parts.glob('part-*.parquet')), default=0)

    def open(self) -> None:
        """Create the folders (reading what is there needs none)."""
        self.out.mkdir(parents=True, exist_ok=True)
        self.parts.mkdir(exist_ok=True)

    def earlier_rows(self) -> list:
        """Every row on disk (rows kept aside, the folded table, then the parts: later ones last)."""
        rows = []
        if self.stale_path.is_file():
            rows += [json.loads(line) for line in self.stale_path.read_text().splitlines() if line.strip()]
        for path in ([self.table_path] if self.table_path.is_file() else []) + sorted(self.parts.glob(
                'part-*.parquet')):
            try:
                table = pq.read_table(path)
            except (OSError, pa.ArrowException):
                continue  # a part cut off by a crash is absent by construction; anything else is not ours
            rows += table.to_pylist()
        return rows

    def finished(self, wanted_hashes) -> dict:
        """{case_hash: row} of the rows already done for the cases asked (the last one of a hash wins)."""
        wanted = set(wanted_hashes)
        return {row['case_hash']: row for row in self.earlier_rows()
                if row.get('case_hash') in wanted and row.get('status') in FINISHED}

    def add(self, row: dict) -> None:
        self.pending.append(row)
        if time.monotonic() - self.last_flush >= FLUSH_S:
            self.flush()

    def flush(self) -> None:
        """The pending rows on disk: a new part first (the table resume reads), then the CSV lines."""
        self.last_flush = time.monotonic()
        if not self.pending:
            return
        table = to_table(self.pending, self.columns)
        path = self.parts / f'part-{self._next_part:06d}.parquet'
        _write_atomic(path, lambda target: pq.write_table(table, target))
        self._next_part += 1
        header = not self.csv_path.is_file() or self.csv_path.stat().st_size == 0
        with self.csv_path.open('ab') as stream:
            pa_csv.write_csv(table, stream, pa_csv.WriteOptions(include_header=header))
            stream.flush()
            os.fsync(stream.fileno())
        self.pending = []

    def fold(self, case_order: dict) -> pa.Table:
        """One table of the SPEC's cases (``case_order``: case_hash -> case_index), written to rows.parquet and
        rows.csv; the parts are removed. Rows of other cases (another SPEC, another code version) are kept aside in
        stale_rows.jsonl, where a later run of their SPEC finds them. Returns the table."""
        self.flush()
        latest, stale = {}, {}
        for row in self.earlier_rows():
            if row.get('case_hash') in case_order:
                previous = latest.get(row['case_hash'])
                if previous is None or previous.get('status') not in FINISHED or row.get('status') in FINISHED:
                    latest[row['case_hash']] = row
            else:
                stale[row.get('case_hash')] = row
        rows = sorted(latest.values(), key=lambda row: case_order[row['case_hash']])
        for row in rows:
            row['case_index'] = case_order[row['case_hash']]
        table = pa.Table.from_pylist(rows, schema=self.schema) if rows else self.schema.empty_table()
        _write_atomic(self.table_path, lambda target: pq.write_table(table, target))
        _write_atomic(self.csv_path, lambda target: pa_csv.write_csv(table, str(target)))
        if stale:
            lines = ''.join(json.dumps(row, default=repr) + '\n' for row in stale.values())
            _write_atomic(self.stale_path, lambda target: target.write_text(lines))
        elif self.stale_path.is_file():
            self.stale_path.unlink()
        for part in self.parts.glob('part-*.parquet'):
            part.unlink()
        self.stale_count = len(stale)
        return table
