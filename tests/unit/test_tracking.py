"""The paper's scenario (docs/model.md §6): circle of eqs. 5-7, start at the
origin at rest with |varpi| = 300 rad/s, no ground, two laps."""

import dataclasses

import numpy as np
import pytest

from tiltrotor_sitl.core import kernel
from tiltrotor_sitl.core.params import SimConfig
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.core.snapshot import ExitReason
from support.paper import LAP_S, TWO_LAPS_US

CFG = SimConfig()


def columns(result):
    return {name: result.table[:, i] for i, name in enumerate(kernel.LOG_COLUMNS)}


def last_lap_rms(c):
    t = c["t_s"]
    keep = t >= t[-1] - LAP_S
    return float(np.sqrt(np.mean(c["err_m"][keep] ** 2)))


def run(config, until_us=TWO_LAPS_US):
    return Simulation(config).run(until_us, 10_000)


def test_paper_setting_tracks_the_circle_within_3_cm(paper_run):
    assert paper_run.exit_reason is ExitReason.COMPLETED
    c = columns(paper_run)
    assert c["t_s"][-1] == pytest.approx(2 * LAP_S, abs=0.01)
    assert last_lap_rms(c) <= 0.03
    # it starts 5 m from the reference and the error "decreases near to zero"
    assert c["err_m"][0] == pytest.approx(5.0, abs=1e-6)
    assert c["err_m"][-1] < 0.03


def test_full_feedforward_tracks_within_2_mm():
    cfg = dataclasses.replace(CFG, controller=dataclasses.replace(CFG.controller, feedforward_acceleration=True))
    res = run(cfg)
    assert res.exit_reason is ExitReason.COMPLETED
    assert last_lap_rms(columns(res)) <= 0.002


def test_no_rotor_clipped_after_10_s_and_rotor_speeds_continuous_and_periodic(paper_run):
    c = columns(paper_run)
    t = c["t_s"]
    late = t > 10.0
    assert c["saturated"][late].sum() == 0
    rot = np.stack([c[f"rotor{i}_rad_s"] for i in range(1, 5)], axis=1)
    # the initial speeds (300 rad/s, too little to hover) jump to the first command; after the
    # first second every step changes a rotor by far less than its swing over a gait period
    settled = rot[t > 1.0]
    swing = np.ptp(settled, axis=0)
    assert np.abs(np.diff(settled, axis=0)).max() < 0.02 * swing.min()
    # periodic with the gait (10 s): over the last lap, varpi(t + T) = varpi(t)
    period_rows = int(round(10.0 / 0.01))
    last = rot[t >= t[-1] - LAP_S]
    assert np.abs(last[period_rows:] - last[:-period_rows]).max() < 1e-3 * swing.min()


def test_the_log_never_holds_nan(paper_run):
    assert np.all(np.isfinite(paper_run.table))


@pytest.mark.parametrize("name", ["gait2", "gait3"])
def test_red_gaits_fail_under_sign_fixed_saturation_with_a_named_reason(name):
    """The paper's red-gait failure, named when it happens: the rotors clip from t = 0 and the
    roll reaches 90 deg (det Delta = cos(phi) D_z / m = 0) about 0.2 s later."""
    res = run(dataclasses.replace(CFG, gait=name))
    assert res.exit_reason is ExitReason.LOST_CONTROL
    assert res.first_saturation_us == 0
    assert 0 < res.lost_control_us == res.t_end_us <= 500_000
    assert "roll" in res.failure_detail and "first rotor saturation at t = 0.000 s" in res.failure_detail
    c = columns(res)
    assert c["t_s"][-1] == pytest.approx(res.t_end_us / 1e6)  # the table's last row is the loss
    assert abs(c["roll_rad"][-1]) >= np.pi / 2 and c["saturated"][-1] == 1.0
    assert np.all(np.abs(c["roll_rad"][:-1]) < np.pi / 2)  # named the first time, not after many passes
    assert res.saturated_steps > 0
    assert res.gait_check.predicts_saturation
    assert res.t_end_us < TWO_LAPS_US
    assert np.all(np.isfinite(res.table))


@pytest.mark.parametrize("name", ["gait2", "gait3"])
def test_red_gaits_track_with_reversible_motors(name):
    cfg = dataclasses.replace(CFG, gait=name, limits=dataclasses.replace(CFG.limits, reversible_motors=True))
    res = run(cfg)
    assert res.exit_reason is ExitReason.COMPLETED
    c = columns(res)
    assert last_lap_rms(c) <= 0.03
    # rotors 3 and 4 really do spin against their usual direction
    assert np.all(c["rotor3_rad_s"][c["t_s"] > 10] > 0) and np.all(c["rotor4_rad_s"][c["t_s"] > 10] < 0)
