"""`tiltrotor-sitl simulate` starts light (issue 14, README "The paper's simulation"): it imports
none of the stacks other commands need, nor pandas nor scipy.linalg, and on the C kernel not numba
at all (core/backend.py); its CSV and Parquet are the core's own table to the last bit."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

import numpy as np
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from support.service import CLI, ROOT
from tiltrotor_sitl.cli.main import build_parser
from tiltrotor_sitl.cli.simulate import build_run
from tiltrotor_sitl.core import backend, layout
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.telemetry import state_table

#: top-level packages (and package modules) simulate must never load
NOT_IMPORTED = ("pandas", "polars", "zenoh", "pymavlink", "dask", "distributed", "matplotlib", "foxglove",
                "mcap", "orjson", "tqdm", "tiltrotor_sitl.mavlink", "tiltrotor_sitl.service",
                "tiltrotor_sitl.sweep", "tiltrotor_sitl.flight.logic")


def _imported(stderr: str) -> set[str]:
    """Module names from ``python -X importtime`` lines: 'import time: self | cumulative | name'."""
    return {line.rsplit("|", 1)[1].strip() for line in stderr.splitlines() if line.startswith("import time:")
            and "|" in line}


#: what the C kernel's simulate does not load either: numba, its compiler, scipy
NOT_IMPORTED_ON_C = ("numba", "llvmlite", "scipy")
BACKENDS = backend.available()


@pytest.mark.parametrize("which", BACKENDS, ids=[b.value for b in BACKENDS])
def test_simulate_imports_only_what_it_uses(tmp_path, which):
    res = subprocess.run([sys.executable, "-X", "importtime", *CLI[1:], "simulate", "--duration", "1",
                          "--out", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, TILTROTOR_KERNEL=which.value))
    assert res.returncode == 0, res.stderr[-2000:]
    assert "wrote            : " in res.stdout  # the last line, flushed before the fast exit
    modules = _imported(res.stderr)
    compiled = "tiltrotor_sitl.core._ckernel" if which is backend.Backend.C else "numba"
    assert "pyarrow.parquet" in modules and compiled in modules  # the parser saw the real list
    never = NOT_IMPORTED + (NOT_IMPORTED_ON_C if which is backend.Backend.C else ())
    loaded = sorted(m for m in modules if any(m == n or m.startswith(n + ".") for n in never))
    assert not loaded
    # numba's probe for scipy's BLAS is hidden (cli/simulate.py): the attempt shows, the package never loads
    assert "scipy.linalg" not in modules


#: (duration s, log rate Hz): a short table (pyarrow writes its CSV) and one of more than
#: state_table.POLARS_MIN_ROWS rows (polars writes it)
TABLES = {"short": (3, 200), "long": (70, 1000)}


@pytest.mark.parametrize("duration_s, rate_hz", TABLES.values(), ids=TABLES)
def test_the_tables_are_the_cores_table_bit_for_bit(tmp_path, duration_s, rate_hz):
    argv = ["simulate", "--duration", str(duration_s), "--log-rate", str(rate_hz), "--out", str(tmp_path)]
    res = subprocess.run([*CLI, *argv], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    config, reference, _ = build_run(build_parser("simulate").parse_args(argv))
    core = Simulation(config, reference=reference).run(duration_s * 1_000_000, 1_000_000 // rate_hz).table
    assert (core.shape[0] >= state_table.POLARS_MIN_ROWS) == (duration_s == TABLES["long"][0])
    parquet = pq.read_table(tmp_path / "state.parquet")
    assert parquet.column_names == list(layout.LOG_COLUMNS)
    assert np.array_equal(np.column_stack(list(parquet.to_pydict().values())), core, equal_nan=True)
    lines = (tmp_path / "state.csv").read_text().splitlines()
    assert lines[0] == ",".join(layout.LOG_COLUMNS)  # bare names, as before
    csv = np.loadtxt(tmp_path / "state.csv", delimiter=",", skiprows=1)
    assert np.array_equal(csv, core, equal_nan=True)  # every number reads back to the same float64
    assert pacsv.read_csv(tmp_path / "state.csv").column_names == list(layout.LOG_COLUMNS)


def test_no_csv_writes_the_parquet_only(tmp_path):
    res = subprocess.run([*CLI, "simulate", "--duration", "1", "--no-csv", "--out", str(tmp_path)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert not (tmp_path / "state.csv").exists() and (tmp_path / "state.parquet").exists()
    assert pq.read_table(tmp_path / "state.parquet").num_rows == 101
