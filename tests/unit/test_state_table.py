"""The state table's encoder (telemetry/state_table.py): both CSV writers give back every float64
to the bit (nan, inf, -0 and subnormals included) under the bare header line, the Parquet file is
the table itself, and a table stored by column reaches Arrow without a copy."""

from __future__ import annotations

import io
import math
import struct

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tiltrotor_sitl.core import layout
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.telemetry import state_table

NAMES = ("t_s", "a", "b")
SPECIAL = [0.0, -0.0, math.nan, math.inf, -math.inf, 5e-324, -2.2250738585072014e-308, 1.7976931348623157e308,
           1.0, -3.0, 1e15, 1e16, 1e-5, 1e-7, 0.1, 1 / 3, 123456789.0, 1e22]
#: the writer by the table's length: below POLARS_MIN_ROWS pyarrow, from it polars (module doc)
WRITERS = {"pyarrow": 1 << 62, "polars": 0}


def _bits(x: float) -> bytes:
    return b"nan" if math.isnan(x) else struct.pack("<d", x)


def _csv(rows: np.ndarray, writer: str, path) -> str:
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(state_table, "POLARS_MIN_ROWS", WRITERS[writer])
        table = state_table.arrow_table(state_table.contiguous_columns(rows), NAMES)
        state_table.write_csv(table, path)
        text = path.read_text()
        assert state_table.csv_rows(table).decode() == text.split("\n", 1)[1]  # the recorder's: the same lines
    return text


@pytest.mark.parametrize("writer", WRITERS)
@settings(max_examples=150, deadline=None)
@given(rows=arrays(np.float64, st.tuples(st.integers(0, 30), st.just(len(NAMES))),
                   elements=st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)))
@example(rows=np.array(SPECIAL * 3, dtype=np.float64).reshape(-1, 3))
def test_every_float64_reads_back_to_the_bit(tmp_path_factory, writer, rows):
    text = _csv(rows, writer, tmp_path_factory.mktemp("csv") / "t.csv")
    lines = text.split("\n")
    assert lines[0] == ",".join(NAMES) and lines[-1] == ""  # the bare header, and every line ends
    body = lines[1:-1]
    assert len(body) == rows.shape[0] and '"' not in text
    got = [[float(v) for v in line.split(",")] for line in body]  # Python's own parser: the strictest
    assert [[_bits(v) for v in r] for r in got] == [[_bits(v) for v in r] for r in rows.tolist()]


@pytest.mark.parametrize("writer", WRITERS)
def test_special_values_are_spelled_as_before(tmp_path, writer):
    rows = np.array([[math.nan, math.inf, -math.inf]])
    assert _csv(rows, writer, tmp_path / "t.csv").split("\n")[1] == "nan,inf,-inf"


def test_a_long_table_reads_back_through_numpy(tmp_path):
    """polars' path for real (no patched threshold): loadtxt reads what it wrote."""
    rng = np.random.default_rng(7)
    rows = np.cumsum(rng.standard_normal((state_table.POLARS_MIN_ROWS + 5, len(NAMES))), axis=0)
    rows[::997, 1] = math.nan
    rows[::1009, 2] = -0.0
    table = state_table.arrow_table(state_table.contiguous_columns(rows), NAMES)
    state_table.write_csv(table, tmp_path / "t.csv")
    back = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    assert np.array_equal(back.view(np.int64)[~np.isnan(rows)], rows.view(np.int64)[~np.isnan(rows)])
    assert np.array_equal(np.isnan(back), np.isnan(rows))


def test_parquet_is_the_table_in_byte_stream_split_and_zstd(tmp_path):
    rows = np.array(SPECIAL * 3, dtype=np.float64).reshape(-1, 3)
    state_table.write_parquet(state_table.arrow_table(state_table.contiguous_columns(rows), NAMES),
                              tmp_path / "t.parquet")
    back = pq.read_table(tmp_path / "t.parquet")
    assert back.column_names == list(NAMES)
    got = np.column_stack([back.column(n).to_numpy() for n in NAMES])
    assert got.tobytes() == rows.tobytes()  # to the bit, NaN's payload included
    column = pq.ParquetFile(tmp_path / "t.parquet").metadata.row_group(0).column(0)
    assert column.compression == "ZSTD" and "BYTE_STREAM_SPLIT" in column.encodings


def test_a_run_table_reaches_arrow_without_a_copy():
    table = Simulation().run(2_000_000, 10_000).table
    cols = state_table.contiguous_columns(table)
    assert cols.shape == (layout.N_LOG, table.shape[0]) and np.shares_memory(cols, table)
    assert all(cols[i].flags.c_contiguous for i in range(layout.N_LOG))
    block = np.ascontiguousarray(table)  # a row-major block (the recorder's) is transposed once
    copied = state_table.contiguous_columns(block)
    assert not np.shares_memory(copied, block) and np.array_equal(copied, cols)
    arrow = state_table.arrow_table(cols, layout.LOG_COLUMNS)
    assert np.array_equal(np.column_stack([c.to_numpy() for c in arrow.columns]), table)
