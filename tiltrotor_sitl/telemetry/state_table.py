"""The core's state table (one float64 row per logged step, ``layout.LOG_COLUMNS``) as Arrow,
and from there as CSV and Parquet: the one encoder ``simulate`` and the run recorder share.

* **Arrow from contiguous columns.**  Each column is one contiguous float64 array, whose
  memory Arrow takes as is (``Simulation.run`` stores its table so; a row-major block is
  transposed once).  ``pa.table(dict)`` of strided column views copies each column element
  by element, and it, ``pa.array`` and ``Array.to_numpy`` import pandas when it is installed
  (0.2-0.35 s of start-up, issue 14); nothing here does (tests/integration/test_cli_startup.py).
* **CSV, exact.**  Each float is written as the shortest text that reads back to the same
  float64 (0.1, 1e-20, nan, inf, -0), so the CSV round-trips exactly
  (tests/unit/test_state_table.py); ``np.savetxt`` with ``%.9g`` cost 12 s for 200 laps.  The
  header is the bare column names, one line, as ``np.savetxt`` wrote it (pyarrow would quote
  them).  Two maintained writers, chosen by the table's length (:data:`POLARS_MIN_ROWS`):

  - below it **pyarrow** (``pyarrow.csv.write_csv``), which ``simulate`` has imported
    already: a two-lap table and every block of the run recorder;
  - from it on **polars** (``DataFrame.write_csv``, ryu digits), 2.7x less CPU per row
    (1.3 against 3.6-4.2 us for a 40-column row; 200 laps: about 1.8 s against 5.5 s), whose
    import costs about 0.17 s: imported only here, so ``simulate`` starts without it.

  The two spell the same float64 the same way except for integral values, which polars writes
  with a ``.0`` (``1.0``, ``-0.0``, ``1000000000000000.0``; pyarrow: ``1``, ``-0``, ``1e+15``);
  polars' ``NaN`` is written ``nan`` as pyarrow writes it (a null written as ``nan``: the
  table has no nulls).  Every CSV reader reads both as the same number.
* **Parquet** (:func:`write_parquet`): plain ``BYTE_STREAM_SPLIT`` pages (the encoding the
  format has for floats: the bytes of each position together, which compress) with zstd at
  level 1.  pyarrow's default, a dictionary per column, snappy, spends 2.0 s of CPU on 200
  laps building dictionaries that overflow on continuous data, for a 332 MB file; this is
  0.8 s and 214 MB.  Readers: pyarrow, polars, DuckDB, Spark (parquet-mr >= 1.12).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

#: the CSV's data lines (its header is written by :func:`csv_header`)
_ROWS_ONLY = pacsv.WriteOptions(include_header=False)
#: from this many rows the CSV is written by polars: its 0.17 s import is paid back past about
#: 50,000 rows (2.4-2.9 us less per row).  The run recorder's blocks (4096 rows) stay below.
POLARS_MIN_ROWS = 65_536
#: ``write_parquet``'s options (module doc)
PARQUET_OPTIONS = {"use_dictionary": False, "column_encoding": "BYTE_STREAM_SPLIT",
                   "compression": "zstd", "compression_level": 1}


def schema(names: Sequence[str]) -> pa.Schema:
    return pa.schema([(name, pa.float64()) for name in names])


def contiguous_columns(rows: np.ndarray) -> np.ndarray:
    """``rows`` (n, n_cols) as (n_cols, n) float64, each column one contiguous array: a view
    when it is stored so already (``Simulation.run``'s table), else a transposed copy."""
    cols = np.asarray(rows, dtype=np.float64).T
    return cols if cols.strides[1] == cols.itemsize else np.ascontiguousarray(cols)


def arrow_table(cols: np.ndarray, names: Sequence[str]) -> pa.Table:
    """:func:`contiguous_columns` as an Arrow table without a copy: each column's memory
    becomes the values buffer of a float64 array (``Array.from_buffers``).  ``pa.array`` and
    ``to_numpy`` would ask pandas about the data (importing it when installed)."""
    arrays = [pa.Array.from_buffers(pa.float64(), cols.shape[1], [None, pa.py_buffer(cols[i])])
              for i in range(cols.shape[0])]
    return pa.Table.from_arrays(arrays, schema=schema(names))


def csv_header(names: Sequence[str]) -> bytes:
    return (",".join(names) + "\n").encode()


def _write_rows(table: pa.Table, sink: BinaryIO) -> None:
    """The table's data lines into ``sink``, by the writer its length calls for (module doc)."""
    if table.num_rows < POLARS_MIN_ROWS:
        pacsv.write_csv(table, sink, write_options=_ROWS_ONLY)
        return
    import polars as pl  # here only: 0.17 s of import that a short table does not repay

    frame = pl.from_arrow(table)
    has_nan = frame.select(pl.all().is_nan().any()).row(0)
    nan_columns = [name for name, nan in zip(frame.columns, has_nan) if nan]
    if nan_columns:
        frame = frame.with_columns(pl.col(nan_columns).fill_nan(None))
    frame.write_csv(sink, include_header=False, null_value="nan")


def csv_rows(table: pa.Table) -> bytes:
    """The table's data lines (no header) as CSV text."""
    sink = io.BytesIO()
    _write_rows(table, sink)
    return sink.getvalue()


def write_csv(table: pa.Table, path: Path) -> None:
    """The whole table: the header line, then every row."""
    with open(path, "wb") as sink:
        sink.write(csv_header(table.column_names))
        _write_rows(table, sink)


def write_parquet(table: pa.Table, path: Path) -> None:
    import pyarrow.parquet as pq

    pq.write_table(table, str(path), **PARQUET_OPTIONS)
