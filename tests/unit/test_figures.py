"""The paper's figures and summary.json, checked as a reader would: the files are there and are
real pictures; the numbers behind them say what the paper says (README "The paper's figures")."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest

from tiltrotor_sitl.analysis import metrics as analysis
from tiltrotor_sitl.analysis import figures
from tiltrotor_sitl.core import gait
from tiltrotor_sitl.core import kernel
from tiltrotor_sitl.analysis import map_figures
from tiltrotor_sitl.analysis import paper_figures
from tiltrotor_sitl.core import presets
from tiltrotor_sitl.core.params import VehicleParams
from tiltrotor_sitl.core.sim import Simulation

PAPER_FIGURES = [
    "fig02_colour_map_positive.png", "fig03_colour_map_negative.png", "fig04_gaits.png",
    "fig05_unacceptable_gait1.png", "fig06_unacceptable_gait2.png", "fig07_unacceptable_gait3.png",
    "fig08_gait1_period.png", "fig09_rotor_speeds.png", "fig10_trajectory.png", "fig11_error.png",
]
#: drawn for the tuned defaults beside the paper preset's
BESIDE_FIGURES = ["fig09_rotor_speeds_tuned.png", "fig10_trajectory_tuned.png", "fig11_error_tuned.png",
                  "fig12_tracking_outcomes_tuned.png"]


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
    summary = paper_figures.make_figures(out, progress=messages.append)
    return out, summary, messages


def test_every_paper_figure_is_a_real_png(made):
    out, summary, messages = made
    for name in PAPER_FIGURES + ["fig12_tracking_outcomes.png"] + BESIDE_FIGURES:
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
    # docs/model.md §5: the fraction for the +-80 deg square and for every attitude
    g = made[1]["gaits"]
    full = analysis.WINDOW_FULL
    for name in ("gait1", "gait2", "gait3"):
        assert g[name]["acceptable_fraction_80deg"] == 1.0, name
        # over all attitudes, det Delta = cos(phi) D_z / m loses exactly the grid's columns phi = +-90 deg
        assert g[name]["acceptable_fraction_full"] == pytest.approx(1 - 2 / full.n_roll), name
        assert g[name]["no_unacceptable_attitude_within_80deg"], name
        assert not g[name]["no_unacceptable_attitude"], name
        assert g[name]["unacceptable_line_rolls_deg"] == pytest.approx([-90.0, 90.0]), name
        assert g[name]["unacceptable_curve_points"] == 0, name
    for name in ("gait1-biased", "gait2-biased", "gait3-biased"):
        assert not g[name]["no_unacceptable_attitude_within_80deg"], name
        assert g[name]["acceptable_fraction_full"] < g[name.replace("-biased", "")]["acceptable_fraction_full"], name
    # the paper: biased Gait 2 is very sensitive to the attitude (inside the 80 deg square too)
    assert g["gait2-biased"]["acceptable_fraction_80deg"] < 0.9
    assert g["gait3-biased"]["acceptable_fraction_80deg"] < 0.95
    assert g["gait2-biased"]["acceptable_fraction_80deg"] <= g["gait3-biased"]["acceptable_fraction_80deg"]


def _coloured_lines(fig, colour: str):
    """The Line2D artists of ``colour`` that carry at least one finite point (legend proxies are empty)."""
    ax = fig.axes[0]
    return [ln for ln in ax.lines if ln.get_color() == colour
            and np.any(np.isfinite(np.asarray(ln.get_xdata(), float)) & np.isfinite(np.asarray(ln.get_ydata(), float)))]


@pytest.mark.parametrize("name", ["gait1", "gait2", "gait3"])
def test_figs_5_to_7_draw_red_and_blue_sets_over_the_full_window(made, name):
    g = made[1]["gaits"]
    spec = gait.get_gait(name)
    fractions = {n: {w.name: g[n][f"acceptable_fraction_{w.name}"] for w in analysis.WINDOWS}
                 for n in (name, f"{name}-biased")}
    fig = map_figures.unacceptable_figure(spec, spec.biased(0.8), VehicleParams(), fractions)
    ax = fig.axes[0]
    assert ax.get_xlim() == (-180.0, 180.0) and ax.get_ylim() == (-90.0, 90.0)
    red = _coloured_lines(fig, map_figures.PLOT_COLOUR["red"])
    blue = _coloured_lines(fig, map_figures.PLOT_COLOUR["blue"])
    assert red and blue
    # on the gait surface the red set is the two vertical lines roll = +-90 deg
    red_x = sorted({float(x) for ln in red for x in ln.get_xdata()})
    assert red_x == pytest.approx([-90.0, 90.0])
    # the blue curves are det Delta = 0 of the biased gait, over the whole roll range
    pts = np.concatenate([np.c_[ln.get_xdata(), ln.get_ydata()] for ln in blue])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    assert pts[:, 0].min() < -170 and pts[:, 0].max() > 170
    # the legend gives both fractions for both sets
    text = " ".join(t.get_text() for t in ax.get_legend().get_texts())
    for n in fractions:
        for w in analysis.WINDOWS:
            assert f"{100 * fractions[n][w.name]:.1f} %" in text
    assert "of the ±80° square" in text and "of all attitudes" in text


def test_gait1_tracks_the_circle_with_both_presets(made):
    # docs/model.md §6: Gait 1 tracks; the paper preset tracks too, and its README number
    tr = made[1]["tracking"]
    assert list(tr) == ["paper", "tuned"]
    for set_name, bound, ff_bound in (("paper", 0.11, 0.02), ("tuned", 0.03, 0.002)):
        run, ff = tr[set_name]["gait1"], tr[set_name]["gait1_feedforward"]
        for r in (run, ff):
            assert r["exit_reason"] == "COMPLETED", set_name
            assert r["laps_complete"] == 2
            assert r["saturated_rows_after_10s"] == 0
        assert run["last_lap_rms_m"] <= bound, set_name
        assert ff["last_lap_rms_m"] <= ff_bound, set_name
        assert not run["feedforward_acceleration"] and ff["feedforward_acceleration"]


def test_fig9_paper_run_dips_and_its_inputs_are_continuous(made):
    # the paper preset's rotors spin up through a lag (no jump at t = 0) and the altitude dips;
    # the tuned defaults' instantaneous rotors jump at the first command
    tr = made[1]["tracking"]
    paper, tuned = tr["paper"]["gait1"], tr["tuned"]["gait1"]
    c = presets.load_preset("paper").config
    row_s = paper_figures.LOG_INTERVAL_US * 1e-6
    span = c.limits.rotor_speed_max_rad_s - c.limits.rotor_speed_min_rad_s
    lag_bound = span * (1 - math.exp(-row_s / c.plant.rotor_time_constant_s))
    assert paper["max_rotor_step_rad_s"] <= lag_bound
    assert tuned["max_rotor_step_rad_s"] > lag_bound
    assert paper["lowest_z_m"] <= -0.005 and 0.0 < paper["lowest_z_t_s"] < 1.0
    assert made[1]["tracking_scenario"]["sets"]["paper"]["rotor_time_constant_s"] == c.plant.rotor_time_constant_s


@pytest.mark.parametrize("set_name", ["paper", "tuned"])
@pytest.mark.parametrize("gait_name", ["gait2", "gait3"])
def test_red_gaits_fail_with_sign_fixed_rotors_and_track_with_reversible_ones(made, gait_name, set_name):
    # docs/model.md §4: red gaits need reversible rotors
    tr = made[1]["tracking"][set_name]
    fixed, rev = tr[f"{gait_name}_sign_fixed"], tr[f"{gait_name}_reversible"]
    # named when it happens, for the paper's reason: saturated from t = 0, control lost within 0.5 s
    assert fixed["failed"] and fixed["exit_reason"] == "LOST_CONTROL"
    assert "saturation" in fixed["exit_message"]
    assert fixed["saturated_steps"] > 0
    assert fixed["first_saturation_s"] == pytest.approx(0.0, abs=0.01)
    assert fixed["first_saturation_s"] <= fixed["lost_control_s"] == fixed["t_end_s"] < 0.5
    assert "LOST_CONTROL" in fixed["failure_detail"]
    assert fixed["gait_predicts_saturation"]
    assert fixed["t_end_s"] < paper_figures.PAPER_DURATION_US / 1e6
    assert math.isfinite(fixed["final_error_m"])
    assert rev["exit_reason"] == "COMPLETED" and rev["reversible_motors"]
    assert rev["last_lap_rms_m"] <= tr["gait1"]["last_lap_rms_m"] * 1.05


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


def test_fig12_marks_first_saturation_and_loss_of_control():
    # the red-gait failure figure shows when the rotors saturated and when control was lost
    c = presets.load_preset("tuned").config
    runs = {"gait2_sign_fixed": paper_figures._run(c.replace(gait="gait2"))}
    s = runs["gait2_sign_fixed"][1]
    fig = paper_figures._outcomes_figure(runs, "tuned preset")
    right = fig.axes[1]
    text = " ".join(t.get_text() for t in right.get_legend().get_texts())
    assert f"first saturation {s['first_saturation_s']:.3f} s, LOST_CONTROL {s['lost_control_s']:.3f} s" in text
    markers = {ln.get_marker(): (float(ln.get_xdata()[0]), float(ln.get_ydata()[0]))
               for ln in right.lines if ln.get_marker() in ("o", "x") and len(ln.get_xdata())}
    assert markers["o"][0] == pytest.approx(s["first_saturation_s"], abs=0.01)  # at t = 0
    assert markers["x"][0] == pytest.approx(s["lost_control_s"]) and abs(markers["x"][1]) >= 89.0  # at roll 90 deg
