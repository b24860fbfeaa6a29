"""The paper's figures and summary.json, checked as a reader would: the files are there and are
real pictures; the numbers behind them say what the paper says (issue 2 must-hold #3-#5)."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest

from tiltrotor_sitl import analysis, figures, kernel
from tiltrotor_sitl.sim import Simulation

PAPER_FIGURES = [
    "fig02_colour_map_positive.png", "fig03_colour_map_negative.png", "fig04_gaits.png",
    "fig05_unacceptable_gait1.png", "fig06_unacceptable_gait2.png", "fig07_unacceptable_gait3.png",
    "fig08_gait1_period.png", "fig09_rotor_speeds.png", "fig10_trajectory.png", "fig11_error.png",
]


def png_size(path):
    """(width, height) from a PNG's IHDR chunk; fails if the file is not a PNG."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    assert data[-8:-4] == b"IEND", f"{path.name} is truncated"
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    messages = []
    summary = figures.make_figures(out, progress=messages.append)
    return out, summary, messages


def test_every_paper_figure_is_a_real_png(made):
    out, summary, messages = made
    for name in PAPER_FIGURES + ["fig12_tracking_outcomes.png"]:
        p = out / name
        assert p.exists(), name
        w, h = png_size(p)
        assert w >= 500 and h >= 400, (name, w, h)
        assert p.stat().st_size > 20_000, name  # not a blank canvas
        assert name in summary["figures"]
    assert messages, "progress was never reported"


def test_summary_json_is_written_and_matches_the_returned_summary(made):
    out, summary, _ = made
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["gaits"].keys() == summary["gaits"].keys()
    assert on_disk["colour_map"]["grid_n"] == 1000
    assert on_disk["colour_map"]["residual_curve_slope"] == pytest.approx(0.3373, abs=1e-4)


def test_on_surface_gaits_are_fully_acceptable_and_biased_ones_are_not(made):
    # issue 2 must-hold #3
    g = made[1]["gaits"]
    for name in ("gait1", "gait2", "gait3"):
        assert g[name]["acceptable_fraction_80deg"] == 1.0, name
        assert g[name]["acceptable_fraction_89deg"] == 1.0, name
        assert g[name]["no_unacceptable_attitude"], name
    for name in ("gait1-biased", "gait2-biased", "gait3-biased"):
        assert not g[name]["no_unacceptable_attitude"], name
        assert g[name]["acceptable_fraction_89deg"] < 1.0, name
    # the paper: biased Gait 2 is very sensitive to the attitude (inside the 80 deg square too)
    assert g["gait2-biased"]["acceptable_fraction_80deg"] < 0.9
    assert g["gait3-biased"]["acceptable_fraction_80deg"] < 0.95
    assert g["gait2-biased"]["acceptable_fraction_80deg"] <= g["gait3-biased"]["acceptable_fraction_80deg"]


def test_gait1_tracks_the_circle(made):
    # issue 2 must-hold #4
    tr = made[1]["tracking"]
    paper, ff = tr["gait1_paper"], tr["gait1_feedforward"]
    for run in (paper, ff):
        assert run["exit_reason"] == "COMPLETED"
        assert run["laps_complete"] == 2
        assert run["saturated_rows_after_10s"] == 0
    assert paper["last_lap_rms_m"] <= 0.03
    assert ff["last_lap_rms_m"] <= 0.002
    assert not paper["feedforward_acceleration"] and ff["feedforward_acceleration"]


@pytest.mark.parametrize("gait", ["gait2", "gait3"])
def test_red_gaits_fail_with_sign_fixed_rotors_and_track_with_reversible_ones(made, gait):
    # issue 2 must-hold #5
    tr = made[1]["tracking"]
    fixed, rev = tr[f"{gait}_sign_fixed"], tr[f"{gait}_reversible"]
    assert fixed["failed"] and fixed["exit_reason"] == "SATURATED_SINGULAR"
    assert "saturation" in fixed["exit_message"]
    assert fixed["saturated_steps"] > 0
    assert fixed["gait_predicts_saturation"]
    assert fixed["t_end_s"] < figures.PAPER_DURATION_US / 1e6
    assert math.isfinite(fixed["final_error_m"])
    assert rev["exit_reason"] == "COMPLETED" and rev["reversible_motors"]
    assert rev["last_lap_rms_m"] <= 0.03


def test_summary_has_no_nan(made):
    text = json.dumps(made[1])
    assert "NaN" not in text and "Infinity" not in text


def test_tracking_plots_skip_what_the_columns_lack(tmp_path):
    sim = Simulation()
    res = sim.run(2_000_000, 10_000)
    cols = analysis.columns_of(res.table, kernel.LOG_COLUMNS)
    skipped = {}
    full = figures.plot_tracking_figures(cols, tmp_path / "full", "run_", 1.0, skipped=skipped)
    assert skipped == {}
    assert sorted(p.name for p in full) == sorted(f"run_{k}.png" for k in figures.TRACKING_PLOTS)
    for p in full:
        png_size(p)
    # a logged flight with positions only (no rotor speeds, tilts, margin or lap length)
    part = {k: cols[k] for k in ("t_s", "x_m", "y_m", "z_m", "ref_x_m", "ref_y_m", "ref_z_m")}
    some = figures.plot_tracking_figures(part, tmp_path / "part", skipped=skipped)
    assert sorted(p.name for p in some) == ["error.png", "trajectory.png"]
    assert set(skipped) == {"rotor_speeds", "tilts", "decoupling_margin", "lap_rms"}
    assert "rotor1_rad_s" in skipped["rotor_speeds"] and "lap_s" in skipped["lap_rms"]
    # nothing usable: no file, every plot reported
    none = figures.plot_tracking_figures({"t_s": np.arange(3.0)}, tmp_path / "none", skipped=skipped)
    assert none == [] and set(skipped) == set(figures.TRACKING_PLOTS)
