"""Fixed regression cases: configurations and stock-client flights that made the
compiled kernel raise (ZeroDivisionError at the decoupler's h_x / mu) now fly or end with a
named exit reason, with every output finite."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from tiltrotor_sitl.core import frames
from tiltrotor_sitl.flight.types import ACCEPTED
from tiltrotor_sitl.mavlink import setpoints
from tiltrotor_sitl.core.config import config_from_mapping
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.core.events import CircleReference
from tiltrotor_sitl.core.snapshot import ExitReason

from support.finite import assert_snapshot_finite
from support.flight_driver import Driver
from support.service import CLI


BLUE_CIRCLE_TOML = """\
[gait]
path = "circle"
center_rad = [0.0, 0.0]
radius_rad = [0.2, 0.2]
colour = "blue"
"""

AUTHOR_GAINS = {"controller": {"kp_attitude_1_s2": [10.0, 10.0, 10.0], "kd_attitude_1_s": [10.0, 10.0, 10.0],
                               "kp_z_1_s2": 10.0, "kd_z_1_s": 10.0}}


def test_blue_circle_gait_from_a_config_runs_without_a_traceback(tmp_path):
    """Crashed at 0.52 s: the roll demand clamped the asin argument (vv = 0) with f_B,x = 0."""
    cfg = tmp_path / "circle.toml"
    cfg.write_text(BLUE_CIRCLE_TOML)
    out = tmp_path / "out"
    res = subprocess.run([*CLI, "simulate", "--config", str(cfg), "--duration", "5", "--out", str(out),
                          "--no-parquet"], capture_output=True, text=True, timeout=300)
    assert "Traceback" not in res.stderr + res.stdout
    assert res.returncode in (0, 1), res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_reason"] in ExitReason.__members__
    assert (res.returncode == 1) == ExitReason[summary["exit_reason"]].failed
    assert summary["exit_reason"] in res.stdout
    table = np.loadtxt(out / "state.csv", delimiter=",", skiprows=1, ndmin=2)
    assert table.shape[0] > 0 and np.all(np.isfinite(table))


def test_author_gains_with_the_default_outer_loop_do_not_raise():
    """Crashed at 15.0 s with the inner and z loops at K_p = K_d = 10 (the author's gains)."""
    sim = Simulation(config_from_mapping(AUTHOR_GAINS), reference=CircleReference(5.0, 0.1))
    res = sim.run(20_000_000, 10_000)
    assert res.exit_reason in (ExitReason.COMPLETED,) or res.exit_reason.failed
    assert res.t_end_us == 20_000_000 or res.exit_reason.failed
    assert np.all(np.isfinite(res.table))
    assert_snapshot_finite(sim.snapshot())


# ------------------------------------------------------------------ the MAVSDK offboard legs
# SET_POSITION_TARGET_LOCAL_NED type masks as MAVSDK's Offboard plugin sends them
MASK_POSITION_YAW = 0b0000_1101_1111_1000  # x, y, z, yaw (PositionNedYaw)
MASK_VELOCITY_YAW = 0b0000_1001_1100_0111  # vx, vy, vz, yaw (VelocityNedYaw)
MASK_VELOCITY_YAW_RATE = 0b0000_0101_1100_0111  # vx, vy, vz, yaw_rate (VelocityBodyYawspeed)

#: (what, frame, mask, (x, y, z), (vx, vy, vz), yaw_deg, yaw_rate_deg_s, seconds): MAVSDK-Python's
#: offboard_position_ned (first leg), offboard_velocity_ned and offboard_velocity_body examples
LEGS = [
    ("position hold 5 m up", mav.MAV_FRAME_LOCAL_NED, MASK_POSITION_YAW, (0.0, 0.0, -5.0), (0, 0, 0), 0.0, 0.0, 10),
    ("velocity: initial setpoint", mav.MAV_FRAME_LOCAL_NED, MASK_VELOCITY_YAW, (0, 0, 0), (0.0, 0.0, 0.0), 0.0, 0.0, 1),
    ("go up 2 m/s", mav.MAV_FRAME_LOCAL_NED, MASK_VELOCITY_YAW, (0, 0, 0), (0.0, 0.0, -2.0), 0.0, 0.0, 4),
    ("go north 2 m/s, face east", mav.MAV_FRAME_LOCAL_NED, MASK_VELOCITY_YAW, (0, 0, 0), (2.0, 0.0, 0.0), 90.0, 0.0, 4),
    ("go south 2 m/s, face west", mav.MAV_FRAME_LOCAL_NED, MASK_VELOCITY_YAW, (0, 0, 0), (-2.0, 0.0, 0.0), 270.0, 0.0,
     4),
    ("go west 2 m/s, face east", mav.MAV_FRAME_LOCAL_NED, MASK_VELOCITY_YAW, (0, 0, 0), (0.0, -2.0, 0.0), 90.0, 0.0, 4),
    ("go east 2 m/s", mav.MAV_FRAME_LOCAL_NED, MASK_VELOCITY_YAW, (0, 0, 0), (0.0, 2.0, 0.0), 90.0, 0.0, 4),
    ("turn to face south", mav.MAV_FRAME_LOCAL_NED, MASK_VELOCITY_YAW, (0, 0, 0), (0.0, 0.0, 0.0), 180.0, 0.0, 2),
    ("go down 1 m/s, face north", mav.MAV_FRAME_LOCAL_NED, MASK_VELOCITY_YAW, (0, 0, 0), (0.0, 0.0, 1.0), 0.0, 0.0, 4),
    ("body: turn clockwise and climb", mav.MAV_FRAME_BODY_NED, MASK_VELOCITY_YAW_RATE, (0, 0, 0), (0.0, 0.0, -1.0),
     0.0, 60.0, 5),
    ("body: turn back anti-clockwise", mav.MAV_FRAME_BODY_NED, MASK_VELOCITY_YAW_RATE, (0, 0, 0), (0.0, 0.0, 0.0),
     0.0, -60.0, 5),
    ("body: wait", mav.MAV_FRAME_BODY_NED, MASK_VELOCITY_YAW_RATE, (0, 0, 0), (0.0, 0.0, 0.0), 0.0, 0.0, 2),
    ("body: fly a circle", mav.MAV_FRAME_BODY_NED, MASK_VELOCITY_YAW_RATE, (0, 0, 0), (5.0, 0.0, 0.0), 0.0, 30.0, 15),
    ("body: wait", mav.MAV_FRAME_BODY_NED, MASK_VELOCITY_YAW_RATE, (0, 0, 0), (0.0, 0.0, 0.0), 0.0, 0.0, 5),
    ("body: fly a circle sideways", mav.MAV_FRAME_BODY_NED, MASK_VELOCITY_YAW_RATE, (0, 0, 0), (0.0, -5.0, 0.0), 0.0,
     30.0, 15),
    ("body: wait", mav.MAV_FRAME_BODY_NED, MASK_VELOCITY_YAW_RATE, (0, 0, 0), (0.0, 0.0, 0.0), 0.0, 0.0, 8),
]
STREAM_PERIOD_US = 50_000  # MAVSDK re-sends the offboard setpoint at 20 Hz


def _message(frame, mask, pos, vel, yaw_deg, rate_deg_s):
    return mav.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, frame, mask, *pos, *vel, 0.0, 0.0, 0.0, math.radians(yaw_deg), math.radians(rate_deg_s))


#: the leg sequences flown: the whole script, the script without the position leg, the body legs
SEQUENCES = {"position-ned-body": LEGS, "ned-body": LEGS[1:], "body": LEGS[9:]}


@pytest.mark.parametrize("start", ["takeoff", "ground"])
@pytest.mark.parametrize("sequence", list(SEQUENCES))
def test_mavsdk_offboard_velocity_legs_fly_through_the_core_without_a_crash(start, sequence):
    """The legs that killed the service (the 2 m/s west leg with the 180 deg turn to face east,
    then the body-frame legs), as the service turns them into references: each message resolved
    by the codec with the vehicle's heading now (setpoints.setpoint_from_local, in ENU), handed to the flight
    logic, flown at the next control step.  Before the guard, 4 of these 6 flights raised
    ZeroDivisionError (e.g. takeoff + ned-body in the south leg at 17.2 s)."""
    d = Driver()
    assert d.do(d.fl.arm).result == ACCEPTED
    if start == "takeoff":
        assert d.do(d.fl.takeoff, 5.0).result == ACCEPTED
        d.run_until(d.t + 8_000_000)
        assert d.fl.mode == "AUTO.LOITER" and not d.snap.on_ground
    legs = SEQUENCES[sequence]
    snaps = []

    def send(leg):
        _, frame, mask, pos, vel, yaw, rate, _ = leg
        yaw_now = frames.yaw_enu_to_ned(d.snap.euler_rad[2])
        sp = setpoints.setpoint_from_local(_message(frame, mask, pos, vel, yaw, rate), d.snap, yaw_now)
        assert d.do(d.fl.offboard_setpoint, sp).result == ACCEPTED

    send(legs[0])
    assert d.do(d.fl.set_mode, "OFFBOARD").result == ACCEPTED
    for leg in legs:
        t_end = d.t + int(leg[-1] * 1e6)
        while d.t < t_end and not d.snap.exit_reason.failed:
            send(leg)
            d.run_until(min(t_end, d.t + STREAM_PERIOD_US), step_us=STREAM_PERIOD_US)
            snaps.append(d.snap)
        assert not d.snap.exit_reason.failed, f"{leg[0]}: {d.snap.exit_reason.name} at {d.t / 1e6:.3f} s"
    for s in snaps:
        assert_snapshot_finite(s)
    assert d.fl.mode == "OFFBOARD" and d.snap.armed


# ------------------------------------------------------------------ simulate: no traceback, ever
HOSTILE_CONFIGS = {
    "author gains": "[controller]\nkp_attitude_1_s2 = [10.0, 10.0, 10.0]\nkd_attitude_1_s = [10.0, 10.0, 10.0]\n"
                    "kp_z_1_s2 = 10.0\nkd_z_1_s = 10.0\n",
    "huge gains": "[controller]\nkp_attitude_1_s2 = [1e9, 1e9, 1e9]\nkd_attitude_1_s = [1e7, 1e7, 1e7]\n"
                  "kp_xy_1_s2 = 1e8\nkd_xy_1_s = 1e6\nkp_z_1_s2 = 1e8\nkd_z_1_s = 1e6\n",
    "rotor lag of half a step": "[plant]\nrotor_time_constant_s = 0.0005\ntilt_time_constant_s = 0.0005\n",
    "diverged on the first step": "[controller]\ndivergence_error_m = 0.5\n[simulation]\n"
                                  "initial_position_enu_m = [900.0, -900.0, 50.0]\n",
    "stopped rotors, tiny limits": "[limits]\nrotor_speed_min_rad_s = 0.0\nrotor_speed_max_rad_s = 1.0\n"
                                   "[simulation]\ninitial_rotor_speed_rad_s = 0.0\n",
}


@pytest.mark.parametrize("name", list(HOSTILE_CONFIGS))
def test_simulate_never_prints_a_traceback_for_a_config_that_loads(tmp_path, name):
    """Exit 0 or 1 (a named exit reason), with the table and the summary written either way."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(HOSTILE_CONFIGS[name])
    out = tmp_path / "out"
    res = subprocess.run([*CLI, "simulate", "--config", str(cfg), "--duration", "3", "--out", str(out),
                          "--no-parquet"], capture_output=True, text=True, timeout=300)
    assert "Traceback" not in res.stderr + res.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert res.returncode == (1 if ExitReason[summary["exit_reason"]].failed else 0), res.stderr
    assert f"exit reason      : {summary['exit_reason']}" in res.stdout
    table = np.loadtxt(out / "state.csv", delimiter=",", skiprows=1, ndmin=2)
    assert table.shape[0] >= 1 and np.all(np.isfinite(table))
    assert table[-1, 0] == pytest.approx(summary["t_end_s"])


@pytest.mark.parametrize("toml, key", [
    ("[controller]\nkp_xy_1_s2 = -1.0\n", "controller.kp_xy_1_s2"),
    ("[gait]\npath = \"circle\"\ncenter_rad = [0.17, 0.0]\nradius_rad = [0.3, 0.3]\n",
     "crosses the residual-sign curve"),
    ("[plant]\nrotor_time_constant_s = nan\n", "plant.rotor_time_constant_s"),
    ("[plant]\nrotor_time_constant_s = 0.0001\n", "plant.rotor_time_constant_s: must be 0 (instant) or at least half"),
])
def test_simulate_answers_bad_input_in_one_line_with_exit_2(tmp_path, toml, key):
    cfg = tmp_path / "c.toml"
    cfg.write_text(toml)
    res = subprocess.run([*CLI, "simulate", "--config", str(cfg), "--duration", "1", "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and key in res.stderr
