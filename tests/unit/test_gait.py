"""Gait surfaces, colours and the checks a gait passes before it flies (docs/model.md §4)."""

import dataclasses
import math

import numpy as np
import pytest

from tiltrotor_sitl.core import gait
from tiltrotor_sitl.core import model
from tiltrotor_sitl.core import colour_map
from tiltrotor_sitl.core.colour_map import robust_tilts, surface_tilts
from tiltrotor_sitl.core.gait import BUILTIN_GAITS, GaitError, GaitSpec, RectanglePath, CirclePath, check_gait
from tiltrotor_sitl.core.params import SimConfig, VehicleParams

V = VehicleParams()
CFG = SimConfig()


def _grid(n=40, lim=1.2):
    a = np.linspace(-lim, lim, n)
    a1, a2 = np.meshgrid(a, a)
    return a1.ravel(), a2.ravel()


def test_plane_A_and_pi_shifts_zero_Dx_Dy_and_each_shift_flips_residual_sign():
    a1, a2 = _grid()
    base = None
    for k in (0, 1):
        for l in (0, 1):
            alpha = np.stack([a1, a2, a1 + k * math.pi, a2 + l * math.pi], axis=-1)
            dx, dy, dz = model.d_components(alpha, V)
            scale = np.abs(dz).max()
            assert np.abs(dx).max() < 1e-12 * scale and np.abs(dy).max() < 1e-12 * scale
            if base is None:
                base = dz
            else:
                keep = np.abs(base) > 1e-6 * scale
                assert np.all(np.sign(dz[keep]) == (-1) ** (k + l) * np.sign(base[keep]))


def test_plane_A_residual_closed_form_has_the_determinants_sign():
    a1, a2 = _grid()
    alpha = np.stack([a1, a2, a1, a2], axis=-1)
    _, _, dz = model.d_components(alpha, V)
    closed = colour_map.plane_a_residual(a1, a2, V)
    keep = np.abs(dz) > 1e-6 * np.abs(dz).max()
    ratio = dz[keep] / closed[keep]
    assert np.all(ratio > 0) and np.ptp(ratio) < 1e-9 * ratio.mean()


def test_residual_changes_sign_on_the_curve_and_hover_is_positive():
    assert colour_map.residual_curve_slope(V) == pytest.approx(0.3373, abs=1e-4)
    assert colour_map.plane_a_residual(0.0, 0.0, V) > 0
    # walk across tan a1 - tan a2 = 0.3373 along a2 = 0
    a_cross = math.atan(colour_map.residual_curve_slope(V))
    assert colour_map.plane_a_residual(a_cross - 0.01, 0.0, V) > 0 > colour_map.plane_a_residual(a_cross + 0.01, 0.0, V)


def test_plane_D_has_zero_residual_and_is_refused():
    g = V.gamma_rad
    a1, a2 = _grid()
    alpha = np.stack([a1, a2, 2 * g - a1, -2 * g - a2], axis=-1)
    dx, dy, dz = model.d_components(alpha, V)
    ref = abs(model.d_components(np.zeros(4), V)[2])
    assert np.abs(dx).max() < 1e-12 * ref and np.abs(dy).max() < 1e-12 * ref and np.abs(dz).max() < 1e-12 * ref
    with pytest.raises(GaitError, match="singular at every attitude"):
        surface_tilts("D", 0.1, 0.2, V)


def test_planes_B_and_C_are_robust():
    g = V.gamma_rad
    rng = np.random.default_rng(1)
    for plane in ("B", "C"):
        for _ in range(10):
            free, other = rng.uniform(-1, 1, 2)
            a1, a2 = (other, -g) if plane == "B" else (g, other)
            a3, a4 = surface_tilts(plane, a1, a2, V, free_rad=free)
            dx, dy, dz = model.d_components(np.array([a1, a2, a3, a4]), V)
            assert abs(dx) < 1e-12 * abs(dz) and abs(dy) < 1e-12 * abs(dz)


def test_every_alpha1_alpha2_has_two_robust_partners_per_residual_sign():
    for a1, a2 in [(0.1, 0.05), (-0.4, 0.3), (0.7, -0.2), (0.5, 0.0)]:
        sols = robust_tilts(a1, a2, V)
        for sign in (1, -1):
            same = [s for s in sols if s.residual_sign == sign]
            assert sorted(s.colour for s in same) == ["blue", "red"]
        for s in sols:
            dx, dy, dz = model.d_components(np.array([a1, a2, s.alpha3_rad, s.alpha4_rad]), V)
            assert abs(dx) < 1e-12 * abs(dz) and abs(dy) < 1e-12 * abs(dz)


def test_worked_red_example_needs_reversed_rotors_3_and_4():
    alpha = np.array([[0.1, 0.05, 0.1 + math.pi, 0.05 + math.pi]])
    speeds = gait.hover_rotor_speeds(alpha, V)[0]
    np.testing.assert_allclose(speeds, [-447, 250, 447, -250], atol=5)


@pytest.mark.parametrize("name", ["gait1", "gait2", "gait3"])
def test_builtin_gaits_are_on_surface_continuous_and_keep_their_colour(name):
    spec = BUILTIN_GAITS[name]
    res = check_gait(spec, CFG)
    assert res.on_surface
    t = np.linspace(0, 2 * spec.period_s, 4001)
    alpha, _ = gait.alpha_at(spec, t, V)
    assert np.abs(np.diff(alpha, axis=0)).max() < 0.01  # continuous: no pi jumps
    np.testing.assert_allclose(alpha[0], alpha[2000], atol=1e-12)  # periodic
    k = 0 if spec.colour == "blue" else 1
    np.testing.assert_allclose(alpha[:, 2], alpha[:, 0] + k * math.pi, atol=1e-12)
    _, _, dz = model.d_components(alpha, V)
    assert np.all(dz > 0)


def test_red_gaits_warn_that_saturation_fails_and_gait1_does_not():
    assert not check_gait(BUILTIN_GAITS["gait1"], CFG).predicts_saturation
    for name in ("gait2", "gait3"):
        res = check_gait(BUILTIN_GAITS[name], CFG)
        assert res.predicts_saturation
        assert any("against its fixed direction" in w and "t = " in w for w in res.warnings)
    rev = dataclasses.replace(CFG, limits=dataclasses.replace(CFG.limits, reversible_motors=True))
    assert not check_gait(BUILTIN_GAITS["gait2"], rev).predicts_saturation


def test_biased_gait_flies_with_an_attitude_sensitivity_warning():
    res = check_gait(BUILTIN_GAITS["gait1-biased"], CFG)
    assert not res.on_surface
    assert any("off the gait surface" in w for w in res.warnings)


def test_path_crossing_the_residual_sign_curve_is_refused_with_its_instant():
    wide = GaitSpec("wide", RectanglePath((0.0, 0.0), (0.3, 0.3)), 8.0, "blue")
    with pytest.raises(GaitError) as exc:
        check_gait(wide, CFG)
    assert "residual-sign curve" in str(exc.value)
    assert exc.value.t_s is not None and 0 < exc.value.t_s < 8.0
    a, _ = gait.alpha_at(wide, [exc.value.t_s], V)
    assert math.tan(a[0, 0]) - math.tan(a[0, 1]) == pytest.approx(colour_map.residual_curve_slope(V), abs=0.01)


def test_tilts_beyond_the_limits_are_refused():
    spec = GaitSpec("far", CirclePath((0.0, 0.0), (0.1, 0.1)), 4.0, "red")
    tight = dataclasses.replace(CFG, limits=dataclasses.replace(CFG.limits, tilt_min_rad=-3.0, tilt_max_rad=3.0))
    with pytest.raises(GaitError, match="tilt 3 = .* beyond limits.tilt_max_rad") as exc:
        check_gait(spec, tight)
    assert exc.value.t_s is not None


def test_path_crossing_a_residual_zero_line_is_refused_too():
    # a2 from 1.2 to 1.6 rad crosses tan a2 = K_f L / K_m (a2 = 1.403 rad)
    spec = GaitSpec("steep", RectanglePath((0.0, 1.4), (0.05, 0.2)), 8.0, "blue")
    with pytest.raises(GaitError, match="residual-zero line tan a2") as exc:
        check_gait(spec, CFG)
    a, _ = gait.alpha_at(spec, [exc.value.t_s], V)
    assert a[0, 1] == pytest.approx(math.atan(V.k_f_N_s2_rad2 * V.arm_length_m / V.k_m_N_m_s2_rad2), abs=0.01)


def test_plane_B_and_C_families_appear_where_they_pass_and_are_robust():
    g = V.gamma_rad
    assert colour_map.robust_families(0.2, 0.3, V) == []
    fams = colour_map.robust_families(g, -g, V)
    assert [f.plane for f in fams] == ["B", "C"]
    for fam in fams:
        for free in (-1.0, 0.3, 2.0):
            a3, a4 = fam.tilts(free)
            dx, dy, dz = model.d_components(np.array([g, -g, a3, a4]), V)
            assert abs(dx) < 1e-12 * abs(dz) and abs(dy) < 1e-12 * abs(dz)
            assert fam.residual_sign(free) == int(np.sign(dz))
