"""Analysis: tracking metrics, the colour map, unacceptable attitudes, acceptable fractions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tiltrotor_sitl import analysis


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
