"""Analysis: tracking metrics, the colour map, unacceptable attitudes, acceptable fractions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tiltrotor_sitl.analysis import metrics as analysis


# --------------------------------------------------------------------- tracking metrics
def test_lap_rms_of_a_known_signal():
    # 100 Hz over 2.5 laps of 10 s: lap 0 error 2 m constant, lap 1 a sine of amplitude 1 (RMS 1/sqrt 2)
    t = np.arange(0, 2500) * 0.01
    err = np.where(t < 10.0, 2.0, np.abs(np.sin(2 * np.pi * t)))
    laps = analysis.lap_rms(t, err, 10.0)
    assert len(laps) == 2  # the half lap at the end is not complete
    assert laps[0] == pytest.approx(2.0)
    assert laps[1] == pytest.approx(1 / math.sqrt(2), rel=1e-3)


def test_lap_rms_counts_a_lap_whose_last_sample_falls_one_interval_short():
    # the paper's 2 laps logged at 100 Hz end at 125.66 s, short of 4 pi / 0.1 = 125.6637 s
    lap = 2 * math.pi / 0.1
    t = np.arange(0, 12567) * 0.01
    assert len(analysis.lap_rms(t, np.ones_like(t), lap)) == 2
    assert analysis.lap_rms(t[:100], np.ones(100), lap) == []


def test_lap_rms_refuses_bad_input():
    with pytest.raises(ValueError, match="lap_s"):
        analysis.lap_rms([0.0, 1.0], [0.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="length"):
        analysis.lap_rms([0.0, 1.0], [0.0], 1.0)


def test_tracking_summary_from_columns():
    t = np.arange(0, 2001) * 0.01  # 0 .. 20 s, 2 laps of 10 s
    err = np.where(t < 10.0, 1.0, 0.01)
    sat = (t < 1.0).astype(float)
    cols = {"t_s": t, "err_m": err, "saturated": sat, "det_ratio": np.linspace(1.0, 0.5, t.size),
            "rotor1_rad_s": -300 * np.ones_like(t), "rotor2_rad_s": 400 * np.ones_like(t)}
    s = analysis.tracking_summary(cols, 10.0)
    assert s["rows"] == t.size
    assert s["final_error_m"] == pytest.approx(0.01)
    assert s["laps_complete"] == 2
    assert s["last_lap_rms_m"] == pytest.approx(0.01)
    assert s["max_error_after_first_lap_m"] == pytest.approx(0.01)
    assert s["saturated_rows"] == 100 and s["saturated_rows_after_10s"] == 0
    assert s["last_saturated_t_s"] == pytest.approx(0.99)
    assert s["min_det_ratio"] == pytest.approx(0.5)
    assert s["max_rotor_speed_rad_s"] == 400 and s["min_rotor_speed_abs_rad_s"] == 300


def test_tracking_summary_derives_the_error_from_positions_when_err_is_missing():
    t = np.arange(0, 101) * 0.1
    cols = {"t_s": t, "x_m": np.zeros_like(t), "y_m": np.zeros_like(t), "z_m": np.zeros_like(t),
            "ref_x_m": 3 * np.ones_like(t), "ref_y_m": 4 * np.ones_like(t), "ref_z_m": np.zeros_like(t)}
    s = analysis.tracking_summary(cols, None)
    assert s["final_error_m"] == pytest.approx(5.0)
    assert s["saturated_rows"] is None and s["last_lap_rms_m"] is None


# --------------------------------------------------------------------- the Two Color Map
from tiltrotor_sitl.core import colour_map
from tiltrotor_sitl.core import gait
from tiltrotor_sitl.core import model  # noqa: E402
from tiltrotor_sitl.core.params import VehicleParams  # noqa: E402

V = VehicleParams()


def test_colour_map_grid_gives_robust_tilts_of_the_asked_residual_sign():
    cm = analysis.colour_map_grid(V, n=61)
    rng = np.random.default_rng(1)
    i1, i2 = rng.integers(0, 61, 40), rng.integers(0, 61, 40)
    for sign in (1, -1):
        for colour in ("blue", "red"):
            a = np.stack([cm.alpha1_rad[i1], cm.alpha2_rad[i2],
                          cm.alpha3_rad[(sign, colour)][i2, i1], cm.alpha4_rad[(sign, colour)][i2, i1]], axis=1)
            dx, dy, dz = model.d_components(a, V)
            scale = model.hover_det(V) * V.mass_kg
            assert np.all(np.abs(dx) < 1e-9 * scale) and np.all(np.abs(dy) < 1e-9 * scale)
            nz = np.abs(dz) > 1e-6 * scale  # off the residual's zero set
            assert np.all(np.sign(dz[nz]) == sign)


def test_alpha3_of_one_colour_lies_on_a_plane():
    cm = analysis.colour_map_grid(V, n=101, lim_rad=1.0)
    a1 = cm.alpha1_rad[None, :]
    # blue: alpha3 = alpha1 (the plane through the origin); red: alpha3 = alpha1 +- pi
    assert np.allclose(cm.alpha3_rad[(1, "blue")], np.broadcast_to(a1, (101, 101)))
    red = cm.alpha3_rad[(1, "red")]
    assert np.allclose(np.abs(red - a1), np.pi)


def test_residual_sign_curve_is_where_the_plane_a_residual_vanishes():
    cm = analysis.colour_map_grid(V, n=11)
    x, y = cm.curve_alpha1_rad, cm.curve_alpha2_rad
    ok = np.isfinite(y)
    assert ok.sum() > 1000
    f = colour_map.residual_sign_factor(x[ok], y[ok], V)
    assert np.max(np.abs(f)) < 1e-12 * V.k_f_N_s2_rad2 * V.arm_length_m * 1e3
    far = np.abs(np.cos(x[ok])) > 0.1  # away from tan -> inf, where the difference loses digits
    assert np.allclose(np.tan(x[ok][far]) - np.tan(y[ok][far]), colour_map.residual_curve_slope(V), atol=1e-9)
    # the residual's sign flips across the curve: hover is positive, past the curve negative
    assert colour_map.plane_a_residual(0.0, 0.0, V) > 0 > colour_map.plane_a_residual(0.4, 0.0, V)


# --------------------------------------------------------------------- unacceptable attitudes
def test_on_surface_gaits_are_singular_only_at_roll_90_deg():
    # det Delta = cos(phi) D_z / m on the gait surface: nothing within |phi| < 90 deg, and over the
    # full roll range exactly the lines phi = +-90 deg, at every instant
    for name in ("gait1", "gait2", "gait3"):
        spec = gait.get_gait(name)
        assert analysis.unacceptable_attitudes(spec, V, roll_limit_rad=np.radians(89.0)).empty, name
        u = analysis.unacceptable_attitudes(spec, V)
        assert not np.any(np.isfinite(u.theta_rad)), name
        assert np.all(np.isfinite(u.line_phi_rad)), name
        assert np.allclose(u.line_rolls(), [-np.pi / 2, np.pi / 2]), name
        alpha, _ = gait.alpha_at(spec, u.t_s[:5], V)
        for a in alpha:
            for theta in (-1.2, 0.0, 0.9):
                assert abs(model.det_delta(a, np.pi / 2, theta, V)) < 1e-9 * model.hover_det(V)


def test_biased_gait_curves_are_where_det_delta_vanishes():
    spec = gait.get_gait("gait2-biased")
    u = analysis.unacceptable_attitudes(spec, V, n_instants=20, n_roll=181)
    assert u.theta_rad.shape == (20, 181)
    assert not u.empty
    i, j = np.nonzero(np.isfinite(u.theta_rad))
    alpha, _ = gait.alpha_at(spec, u.t_s[i], V)
    det = model.det_delta(alpha, u.phi_rad[i, j], u.theta_rad[i, j], V)
    assert np.max(np.abs(det)) < 1e-9 * model.hover_det(V)
    assert np.all(np.abs(u.theta_rad[i, j]) < np.pi / 2)


def test_line_case_when_only_d_x_vanishes():
    # alpha = (0.3, 0, 0.24, 0): alpha2 = alpha4 makes D_x = 0 while alpha1 != alpha3 keeps D_y != 0,
    # so the singular set is the line D_y sin(phi) + D_z cos(phi) = 0 (docs/model.md §5)
    spec = gait.GaitSpec("line", gait.ConstantPath((0.3, 0.0)), 1.0, "blue", 1, bias=0.8)
    u = analysis.unacceptable_attitudes(spec, V, n_instants=4, n_roll=11)
    assert np.all(np.isnan(u.theta_rad)) and np.all(np.isfinite(u.line_phi_rad))
    first, second = u.line_phi_rad[0]
    assert abs(first) < np.pi / 2 and abs(abs(first - second) - np.pi) < 1e-12  # the two roots, pi apart
    alpha, _ = gait.alpha_at(spec, [0.0], V)
    for phi in (first, second):
        for theta in (-1.0, 0.0, 0.7):  # singular at every pitch on that roll
            assert abs(model.det_delta(alpha[0], phi, theta, V)) < 1e-9 * model.hover_det(V)
    # within |phi| < 90 deg only the first root remains
    inner = analysis.unacceptable_attitudes(spec, V, n_instants=4, n_roll=11, roll_limit_rad=np.radians(89.0))
    assert np.allclose(inner.line_rolls(), [first])


# --------------------------------------------------------------------- acceptable fraction
def test_on_surface_gaits_are_acceptable_everywhere_within_80_deg():
    for name in ("gait1", "gait2", "gait3"):
        assert analysis.acceptable_fraction(gait.get_gait(name), V, 80.0) == 1.0, name


@pytest.mark.parametrize("name", ["gait2-biased", "gait3-biased"])
def test_biased_red_gaits_have_unacceptable_attitudes_within_80_deg(name):
    f = analysis.acceptable_fraction(gait.get_gait(name), V, 80.0)
    assert 0.0 < f < 0.95


def test_biased_gait1_has_unacceptable_attitudes_near_the_edge():
    spec = gait.get_gait("gait1-biased")
    assert analysis.acceptable_fraction(spec, V, 89.0, n_grid=179) < 1.0
    assert not analysis.unacceptable_attitudes(spec, V, roll_limit_rad=np.radians(89.0)).empty


def test_full_window_fraction_counts_every_attitude():
    full = analysis.WINDOW_FULL
    phi, theta = full.grid_rad()
    assert phi[0] == -np.pi and phi[-1] == np.pi and np.degrees(theta[-1]) == pytest.approx(89.0)
    assert np.degrees(np.diff(phi)) == pytest.approx(1.0) and np.degrees(np.diff(theta)) == pytest.approx(1.0)
    # on the surface only the two columns phi = +-90 deg are lost; upside down (|phi| > 90 deg) det Delta keeps
    # one sign (negative) over the period, so it is acceptable by the paper's definition
    for name in ("gait1", "gait2", "gait3"):
        _, _, ok = analysis.acceptable_mask(gait.get_gait(name), V, window=full, n_instants=50)
        bad_cols = np.nonzero(~ok.all(axis=0))[0]
        assert np.degrees(phi[bad_cols]) == pytest.approx([-90.0, 90.0]), name
        assert ok[:, ~np.isin(np.arange(phi.size), bad_cols)].all()
    # off the surface the full window is worse than the +-80 deg square for every biased gait
    for name in ("gait1-biased", "gait2-biased", "gait3-biased"):
        spec = gait.get_gait(name)
        f80 = analysis.acceptable_fraction(spec, V, window=analysis.WINDOW_80, n_instants=50)
        ffull = analysis.acceptable_fraction(spec, V, window=full, n_instants=50)
        assert 0.0 < ffull < f80 <= 1.0, name


def test_biased_gait1_has_unacceptable_attitudes_within_80_deg():
    # gait1's tilts reach 0.6 rad, so the 0.8 bias moves alpha3/alpha4 by up to 0.12 rad: D_x, D_y
    # are no longer zero and det Delta vanishes for some attitudes inside |phi|, |theta| <= 80 deg.
    assert analysis.acceptable_fraction(gait.get_gait("gait1-biased"), V, 80.0) < 1.0


def test_acceptable_mask_agrees_with_det_delta_at_sampled_attitudes():
    spec = gait.get_gait("gait3-biased")
    phi, theta, ok = analysis.acceptable_mask(spec, V, 80.0, n_grid=21, n_instants=50)
    t = np.linspace(0, spec.period_s, 50, endpoint=False)
    alpha, _ = gait.alpha_at(spec, t, V)
    for it, jp in [(0, 0), (10, 10), (20, 3), (5, 17), (15, 15)]:
        det = np.array([model.det_delta(a, phi[jp], theta[it], V) for a in alpha]) / model.hover_det(V)
        expected = bool(np.all(det > 1e-3) or np.all(det < -1e-3))
        assert ok[it, jp] == expected


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=60))
def test_finite_median_is_numpys_median_to_the_bit(values):
    """metrics.finite_median stands in for np.median (which imports numpy.ma at its first call)."""
    x = np.array(values)
    assert np.array_equal(np.array(analysis.finite_median(x)).view(np.int64), np.array(float(np.median(x))).view(np.int64))
