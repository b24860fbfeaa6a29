"""The core's state table (one float64 row per logged step, ``layout.LOG_COLUMNS``) as Arrow,
and from there as CSV and Parquet: the one encoder ``simulate`` and the run recorder share.

* **Arrow from contiguous columns.**  The table is transposed once into one contiguous
  float64 array per column, whose memory Arrow takes as is.  ``pa.table(dict)`` of strided
  column views copies each column element by element, and it, ``pa.array`` and
  ``Array.to_numpy`` import pandas when it is installed (0.2-0.35 s of start-up, issue 14);
  nothing here does (tests/integration/test_cli_startup.py).
* **CSV by pyarrow** (``pyarrow.csv.write_csv``), multi-threaded C++: each float is written
  as the shortest text that reads back to the same float64 (``repr`` digits: 0.1, 1e-20,
  -0, nan, inf), so the CSV round-trips exactly; ``np.savetxt`` with ``%.9g`` cost 12 s for
  200 laps (README "The paper's simulation").  The header is the bare column names, one line,
  as ``np.savetxt`` wrote it (pyarrow would quote them).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

#: the CSV's data lines (its header is written by :func:`csv_header`)
_ROWS_ONLY = pacsv.WriteOptions(include_header=False)


def schema(names: Sequence[str]) -> pa.Schema:
    return pa.schema([(name, pa.float64()) for name in names])


def contiguous_columns(rows: np.ndarray) -> np.ndarray:
    """``rows`` (n, n_cols) as (n_cols, n) float64, each column one contiguous array."""
    return np.ascontiguousarray(np.asarray(rows, dtype=np.float64).T)


def arrow_table(cols: np.ndarray, names: Sequence[str]) -> pa.Table:
    """:func:`contiguous_columns` as an Arrow table without a copy: each column's memory
    becomes the values buffer of a float64 array (``Array.from_buffers``).  ``pa.array`` and
    ``to_numpy`` would ask pandas about the data (importing it when installed)."""
    arrays = [pa.Array.from_buffers(pa.float64(), cols.shape[1], [None, pa.py_buffer(cols[i])])
              for i in range(cols.shape[0])]
    return pa.Table.from_arrays(arrays, schema=schema(names))


def csv_header(names: Sequence[str]) -> bytes:
    return (",".join(names) + "\n").encode()


def csv_rows(table: pa.Table) -> bytes:
    """The table's data lines (no header) as CSV text."""
    sink = pa.BufferOutputStream()
    pacsv.write_csv(table, sink, write_options=_ROWS_ONLY)
    return sink.getvalue().to_pybytes()


def write_csv(table: pa.Table, path: Path) -> None:
    """The whole table: the header line, then every row."""
    with pa.OSFile(str(path), "wb") as sink:
        sink.write(csv_header(table.column_names))
        pacsv.write_csv(table, sink, write_options=_ROWS_ONLY)
