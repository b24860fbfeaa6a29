"""`tiltrotor-sitl simulate` as a user runs it (README "The paper's simulation")."""

import json
import os
import subprocess

import numpy as np
import pyarrow.parquet as pq
import pytest

from tiltrotor_sitl.core import kernel
from support.service import CLI, ROOT, run_cli



def test_simulate_writes_the_table_and_a_one_screen_summary(tmp_path):
    out = tmp_path / "run"
    res = run_cli("simulate", "--out", str(out), "--log-rate", "50")  # default: two laps
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert len(lines) <= 12
    text = res.stdout
    assert "exit reason      : COMPLETED" in text and "last-lap RMS" in text and "saturated steps  : 0" in text
    header = (out / "state.csv").read_text().splitlines()[0].split(",")
    assert header == list(kernel.LOG_COLUMNS)
    table = np.loadtxt(out / "state.csv", delimiter=",", skiprows=1)
    two_laps_s = 4 * np.pi / 0.1
    assert table.shape[0] == int(two_laps_s * 50) + 1  # one row per 20 ms from t = 0
    assert np.allclose(np.diff(table[:, 0]), 0.02)
    pq_table = pq.read_table(out / "state.parquet")
    assert pq_table.num_rows == table.shape[0] and pq_table.column_names == list(kernel.LOG_COLUMNS)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_reason"] == "COMPLETED" and summary["last_lap_rms_m"] < 0.03
    # the summary's number is the table's own last lap
    t, err = table[:, 0], table[:, kernel.LOG_COLUMNS.index("err_m")]
    last = (t >= two_laps_s / 2) & (t < two_laps_s)
    assert summary["laps_complete"] == 2
    assert summary["last_lap_rms_m"] == pytest.approx(np.sqrt(np.mean(err[last] ** 2)), rel=1e-3)


def test_red_gait_failure_is_reported_not_raised(tmp_path):
    res = run_cli("simulate", "--gait", "gait2", "--duration", "20", "--out", str(tmp_path))
    assert res.returncode == 1
    assert "Traceback" not in res.stderr
    assert "exit reason      : LOST_CONTROL" in res.stdout and "non-zero saturation made the decoupling matrix Delta singular" in res.stdout
    assert "saturated steps  : " in res.stdout and "(first at t = 0.000 s)" in res.stdout
    assert "failure          : LOST_CONTROL at t = 0." in res.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exit_reason"] == "LOST_CONTROL" and summary["first_saturation_s"] == 0.0
    assert 0.0 < summary["lost_control_s"] == summary["t_end_s"] <= 0.5
    assert "roll" in summary["failure_detail"]
    assert "warning: gait gait2: hover is out of the saturation's reach" in res.stderr
    table = np.loadtxt(tmp_path / "state.csv", delimiter=",", skiprows=1)
    assert np.all(np.isfinite(table))
    assert table[-1, 0] == pytest.approx(summary["lost_control_s"])  # the last row is the loss


def test_reversible_motors_let_gait3_track(tmp_path):
    res = run_cli("simulate", "--gait", "gait3", "--reversible-motors", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "summary.json").read_text())["last_lap_rms_m"] < 0.03


@pytest.mark.parametrize("config_text, needle", [
    ("[vehicle]\nmass_kg = -1.0\n", "vehicle.mass_kg: must be > 0"),
    ("[vehicle]\ninertia_kg_m2 = [1e-3, 0.0, 1e-3]\n", "vehicle.inertia_kg_m2[1]: must be > 0"),
    ("[controller]\nkp_xy_1_s2 = nan\n", "controller.kp_xy_1_s2: must be finite"),
    ("[plant]\nwindd = [0, 0, 0]\n", "plant.windd: unknown key"),
    ("[vehicle\nmass_kg = 1\n", "not valid TOML"),
    ("[gait]\npath = \"rectangle\"\nhalf_width_rad = [0.3, 0.3]\n", "crosses the residual-sign curve"),
])
def test_bad_config_is_refused_with_the_key_and_exit_code_2(tmp_path, config_text, needle):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(config_text)
    res = run_cli("simulate", "--config", str(cfg), "--duration", "1", "--out", str(tmp_path / "o"))
    assert res.returncode == 2
    assert needle in res.stderr
    assert "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_gait_that_breaks_the_theorem_names_the_instant(tmp_path):
    cfg = tmp_path / "wide.toml"
    cfg.write_text('[gait]\nname = "wide"\npath = "rectangle"\nhalf_width_rad = [0.3, 0.3]\nperiod_s = 8.0\n')
    res = run_cli("simulate", "--config", str(cfg), "--out", str(tmp_path / "o"))
    assert res.returncode == 2
    assert "gait 'wide' refused at t = " in res.stderr


@pytest.mark.parametrize("args, needle", [
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["--duration", "-3"], "must be a finite number > 0"),
    (["--reference", "square"], "invalid choice: 'square'"),
    (["--log-rate", "300"], "must divide the physics rate"),
    (["--gait", "gait9"], "unknown gait"),
])
def test_bad_cli_arguments_exit_2(tmp_path, args, needle):
    res = run_cli("simulate", "--out", str(tmp_path), *args)
    assert res.returncode == 2
    assert needle in res.stderr
    assert "Traceback" not in res.stderr


def test_unwritable_output_folder_exits_2(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = run_cli("simulate", "--duration", "1", "--out", str(blocker / "sub"))
    assert res.returncode == 2
    assert "is not writable" in res.stderr


def test_a_reader_that_goes_away_ends_simulate_quietly_with_141(tmp_path):
    # stdout is a pipe whose reader is already gone: the first line cannot be written
    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.run([*CLI, "simulate", "--duration", "0.5", "--out", str(tmp_path / "gone")],
                              stdout=w, stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=300)
    finally:
        os.close(w)
    assert proc.returncode == 141 and "Traceback" not in proc.stderr, proc.stderr
    # `simulate | head -1`: head leaves after the first line, before or after the summary is
    # written (a pipe holds the whole summary if head is slow), so 0 and 141 are both right; the
    # table is whole either way
    out = tmp_path / "head"
    piped = subprocess.run(["bash", "-c", f'"$0" "$@" | head -1; exit "${{PIPESTATUS[0]}}"', *CLI, "simulate",
                            "--duration", "2", "--out", str(out)], capture_output=True, text=True, cwd=ROOT,
                           timeout=300)
    assert piped.returncode in (0, 141) and "Traceback" not in piped.stderr, piped.stderr
    assert len(piped.stdout.splitlines()) == 1
    table = pq.read_table(next(out.glob("*.parquet")))
    assert table.num_rows > 1 and table.column("t_s").to_pylist()[-1] == pytest.approx(2.0, abs=0.05)
