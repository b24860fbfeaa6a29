"""``analyze`` on tables it did not write: the headless simulation's state table (Parquet and
CSV) gives the same lap RMS as the core's own summary; windows, lap inference, bad input."""

from __future__ import annotations

import subprocess

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tiltrotor_sitl.analysis import metrics as analysis
from tiltrotor_sitl.core import kernel
from tiltrotor_sitl.errors import CliError
from tiltrotor_sitl.analysis.logs import analyze, infer_lap_s, select_window
from support.paper import LAP_S
from support.service import SITL



@pytest.fixture(scope="module")
def paper_tables(paper_run, tmp_path_factory):
    """The paper's two laps (conftest) written as Parquet and CSV, as ``simulate`` would."""
    tmp = tmp_path_factory.mktemp("paper")
    result = paper_run
    cols = analysis.columns_of(result.table, kernel.LOG_COLUMNS)
    pq.write_table(pa.table(cols), tmp / "state.parquet")
    np.savetxt(tmp / "state.csv", result.table, delimiter=",", header=",".join(kernel.LOG_COLUMNS), comments="")
    return tmp, cols


@pytest.mark.parametrize("name", ["state.parquet", "state.csv"])
def test_analyze_reproduces_the_core_summary(paper_tables, tmp_path, name):
    tmp, cols = paper_tables
    expected = analysis.tracking_summary(cols, LAP_S)
    s = analyze(tmp / name, tmp_path / "out")
    assert s["lap_source"].startswith("inferred") and s["lap_s"] == pytest.approx(LAP_S, rel=1e-4)
    assert s["window"]["kind"] == "whole log" and s["window"]["rows"] == len(cols["t_s"])
    assert s["tracking"]["lap_rms_m"] == pytest.approx(expected["lap_rms_m"], rel=1e-3)
    assert sorted(p for p in s["plots"]) == sorted(f"{k}.png" for k in
                                                   ("trajectory", "error", "rotor_speeds", "tilts", "decoupling_margin", "lap_rms"))
    assert (tmp_path / "out" / "summary.json").is_file()


def test_windows_and_offboard_stretch(paper_tables):
    _, cols = paper_tables
    n = len(cols["t_s"])
    mode = np.array(["AUTO.TAKEOFF"] * 100 + ["OFFBOARD"] * (n - 200) + ["AUTO.LOITER"] * 100, dtype=object)
    sel, info = select_window({**cols, "mode": mode}, "auto")
    assert info["kind"] == "longest OFFBOARD stretch" and info["first_row"] == 100 and info["rows"] == n - 200
    assert sel["t_s"][0] == 0.0
    sel, info = select_window(cols, "10:20")
    assert info["rows"] == 1001 and sel["t_s"][0] == pytest.approx(0.0)
    with pytest.raises(CliError, match="no rows"):
        select_window(cols, "900:1000")
    with pytest.raises(CliError, match="expected auto, all or T0:T1"):
        select_window(cols, "soon")
    hover = {**cols, "ref_x_m": np.zeros(n), "ref_y_m": np.zeros(n)}
    assert infer_lap_s(hover) is None


def test_bad_logs_are_one_line_errors(tmp_path):
    (tmp_path / "junk.parquet").write_bytes(b"not parquet at all")
    for path, msg in ((tmp_path / "missing.parquet", "no such file"), (tmp_path / "junk.parquet", "not a readable Parquet")):
        r = subprocess.run([SITL, "analyze", str(path)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and msg in r.stderr and r.stderr.count("\n") == 1
