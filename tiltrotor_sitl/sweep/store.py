"""The sweep folder: one spec's results, written so that a kill never leaves a duplicate or a
half-written row.

```
SWEEP_DIR/
  sweep.json                  the spec's digest, axes and case count (analysis.sweep_report reads it)
  results/part-<hash>.parquet one file per finished batch, one row per case (a pyarrow dataset)
  tables/case_id=<id>/state.parquet   with --keep-tables: each case's state table (hive partitions)
  mcap/<id>.mcap              with --mcap: the same table as an MCAP log (the channels of ``log``
                              and ``view``; kept apart so that ``tables/`` stays one Parquet dataset)
  .lock                       held (flock) while a sweep writes here
```

Every file is written to a ``.``-prefixed temporary name in its folder and renamed into place
(``os.replace``, atomic on POSIX); pyarrow's dataset discovery ignores ``.``-prefixed files, so
a kill mid-write leaves nothing a reader sees (and the next run deletes the leftovers).  A
batch's state tables are renamed into place before its results file, so a result row implies
its table.  The client writes; workers only return rows, so a worker lost mid-batch writes
nothing and Dask runs its batch again elsewhere.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from ..analysis.sweep_report import MCAP_DIR, RESULTS_DIR, SWEEP_JSON, TABLES_DIR
from ..core import layout
from ..errors import CliError
from .cases import Case
from .runner import METRICS
from .spec import SweepSpec


def _arrow_type(values: list[Any]) -> pa.DataType:
    """One column type for every value an axis takes (so every batch file has the same schema)."""
    if all(isinstance(v, bool) for v in values):
        return pa.bool_()
    if all(isinstance(v, str) for v in values):
        return pa.string()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return pa.float64()
    if all(isinstance(v, (list, tuple)) and all(isinstance(x, (int, float)) for x in v) for v in values):
        return pa.list_(pa.float64())
    return pa.string()  # mixed: the value's JSON text


def result_schema(spec: SweepSpec, cases: list[Case]) -> pa.Schema:
    fields = [pa.field("case_id", pa.string()), pa.field("seed", pa.int64())]
    for axis in spec.axes:
        fields.append(pa.field(axis.key, _arrow_type([c.inputs[axis.key] for c in cases])))
    fields += [pa.field(name, pa.type_for_alias(kind)) for name, kind in METRICS]
    return pa.schema(fields)


def _coerce(value: Any, kind: pa.DataType) -> Any:
    if value is None:
        return None
    if kind == pa.float64():
        return float(value)
    if kind == pa.string() and not isinstance(value, str):
        return json.dumps(value)
    if pa.types.is_list(kind):
        return [float(x) for x in value]
    return value


#: writes a state table ({column: array}) to a path, raising OSError when a write fails: the
#: MCAP writer, given by the CLI (``telemetry.log_mcap.write_table_mcap``; telemetry sits above)
TableWriter = Callable[[Path, Mapping[str, np.ndarray]], None]


def _atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Whole or not at all; a write that fails (a full disk) removes its temporary file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _atomic_write(table: pa.Table, path: Path) -> None:
    _atomic(path, lambda tmp: pq.write_table(table, tmp))


class SweepFolder:
    """The folder of one spec, locked for as long as it is open (a context manager)."""

    def __init__(self, root: Path, spec: SweepSpec, cases: list[Case], *, parquet_tables: bool = True,
                 mcap_writer: TableWriter | None = None):
        self.root = Path(root)
        self.results = self.root / RESULTS_DIR
        self.tables = self.root / TABLES_DIR
        self.mcap = self.root / MCAP_DIR
        self.parquet_tables, self.mcap_writer = parquet_tables, mcap_writer
        try:
            self.results.mkdir(parents=True, exist_ok=True)
            self._lock = open(self.root / ".lock", "a")
        except OSError as exc:
            raise CliError(f"--out {self.root}: not writable: {exc.strerror or exc}") from None
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            raise CliError(f"--out {self.root}: another sweep is writing to this folder") from None
        meta = {"spec_digest": spec.digest, "spec_path": spec.path, "axes": [a.key for a in spec.axes],
                "grid_axes": [a.key for a in spec.grid], "random_axes": [a.key for a in spec.random],
                "cases": len(cases), "seed": spec.seed}
        path = self.root / SWEEP_JSON
        if path.exists():
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError):
                old = {}
            if old.get("spec_digest") != spec.digest:
                self.close()
                raise CliError(f"--out {self.root} holds the results of another spec "
                               f"({old.get('spec_path', '?')}): give a new folder")
        else:
            tmp = path.with_name(".sweep.json.tmp")
            tmp.write_text(json.dumps(meta, indent=2) + "\n")
            os.replace(tmp, path)
        for stale in list(self.results.glob(".*.tmp")) + list(self.tables.glob("*/.*.tmp")) + list(self.mcap.glob(".*.tmp")):
            stale.unlink(missing_ok=True)  # a write a kill interrupted: no reader ever saw it
        self.schema = result_schema(spec, cases)

    def __enter__(self) -> "SweepFolder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if not self._lock.closed:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()

    def done_ids(self) -> set[str]:
        """The ids of every case with a row (finished, failed or errored)."""
        if not any(self.results.glob("*.parquet")):
            return set()
        table = ds.dataset(self.results, format="parquet").to_table(columns=["case_id"])
        return set(table.column("case_id").to_pylist())

    def write_batch(self, results: list[tuple[dict[str, Any], np.ndarray | None]]) -> None:
        """The state tables (if kept), then the rows: each file atomically.  A failed write (a full
        disk: an OSError, from pyarrow or the TableWriter) ends the sweep with one line: every
        batch written before is whole, and the same command resumes."""
        try:
            self._write_batch(results)
        except OSError as exc:
            raise CliError(f"--out {self.root}: write failed ({exc.strerror or exc}); the batches written before "
                           f"are kept: the same command resumes once there is room") from None

    def _write_batch(self, results: list[tuple[dict[str, Any], np.ndarray | None]]) -> None:
        for row, table in results:
            if table is None:
                continue
            columns = {n: table[:, i] for i, n in enumerate(layout.LOG_COLUMNS)}
            if self.parquet_tables:
                folder = self.tables / f"case_id={row['case_id']}"
                folder.mkdir(parents=True, exist_ok=True)
                _atomic_write(pa.table(columns), folder / "state.parquet")
            if self.mcap_writer is not None:
                self.mcap.mkdir(parents=True, exist_ok=True)
                _atomic(self.mcap / f"{row['case_id']}.mcap", lambda tmp: self.mcap_writer(tmp, columns))
        columns = {f.name: [_coerce(row.get(f.name), f.type) for row, _ in results] for f in self.schema}
        name = hashlib.sha256(",".join(sorted(r["case_id"] for r, _ in results)).encode()).hexdigest()[:16]
        _atomic_write(pa.table(columns, schema=self.schema), self.results / f"part-{name}.parquet")
