"""Issue 9 item 1 against the real service (subprocess) over 127.0.0.1 with pymavlink: MAVSDK's
offboard_position_ned.py steps (position-only setpoints, type_mask 0x9F8 as MAVSDK sends them)
are flown within PX4's MPC_* limits, measured from LOCAL_POSITION_NED in vehicle time; a kill
in the air is a crash (STATUSTEXT CRITICAL, respawn landed and disarmed at home), not a landing."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as M

SPEEDUP = 10
HOME_ALT = 488.0
SERVICE = dict(speedup=SPEEDUP)
#: MAVSDK's set_position_ned: position and yaw used; velocity, acceleration and yaw rate ignored
POSITION_ONLY = 0x9F8
#: the stated tolerance on the vehicle's measured speed over a limit (README "Offboard and auto limits")
OVERSHOOT = 1.15
LAND_SPEED_TOL_M_S = 0.2


def _quiet(c):
    c.set_interval(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50)
    for mid in (M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_ODOMETRY,
                M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_TIMESYNC):
        c.set_interval(mid, -1)


def _stream(c, ned, yaw_rad, secs, samples, on_tick=None):
    """Send one position-only setpoint at 20 Hz of vehicle time for ``secs``; keep LOCAL_POSITION_NED."""
    end = c.t_ms + int(secs * 1000)
    next_sp = c.t_ms
    while c.t_ms < end:
        if c.t_ms >= next_sp:
            c.send_position_target(*ned, mask=POSITION_ONLY, yaw=yaw_rad)
            next_sp += 50
            if on_tick:
                on_tick()
        m = c.recv(0.2)
        if m is not None and m.get_type() == "LOCAL_POSITION_NED":
            samples.append(m)


def test_offboard_position_ned_steps_are_flown_within_the_mpc_limits(svc):
    c = svc.client
    c.wait_type("HEARTBEAT", 10)
    _quiet(c)
    prm = {}
    for name in ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_LAND_SPEED"):
        c.mav.param_request_read_send(1, 1, name.encode(), -1)
        prm[name] = c.wait_type("PARAM_VALUE", 5, lambda m, n=name: m.param_id == n).param_value
    samples = []
    state = {"armed": False}

    def start():  # as the example: setpoints first, then OFFBOARD and arm
        if not state["armed"] and len(samples) > 5:
            assert c.set_mode("OFFBOARD").result == M.MAV_RESULT_ACCEPTED
            assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
            state["armed"] = True

    c.stream_setpoints()  # the stream outlives this process's hiccups (support/setpoint_streamer.py)
    _stream(c, (0.0, 0.0, 0.0), 0.0, 1.0, samples, start)
    assert state["armed"]
    flown = []
    for n, e, d, yaw_deg, secs in ((0.0, 0.0, -5.0, 0.0, 10), (5.0, 0.0, -5.0, 90.0, 10),
                                   (5.0, 10.0, -5.0, 90.0, 15), (0.0, 10.0, 0.0, 180.0, 10)):
        leg = []
        _stream(c, (n, e, d), math.radians(yaw_deg), secs, leg)
        flown += leg
    c.stop_streaming()
    hor = max(math.hypot(m.vx, m.vy) for m in flown)
    up = max(-m.vz for m in flown)
    down = max(m.vz for m in flown)
    # the touchdown: the descent rate in the last 30 cm above the ground
    touch = max(m.vz for m in flown if 0.02 < -m.z < 0.3 and m.time_boot_ms > flown[-1].time_boot_ms - 12000)
    print(f"offboard_position_ned steps at --speedup {SPEEDUP}: max horizontal {hor:.2f} m/s, up {up:.2f} m/s, "
          f"down {down:.2f} m/s, touchdown {touch:.2f} m/s; limits {prm}")
    assert hor <= prm["MPC_XY_VEL_MAX"] * OVERSHOOT
    assert up <= prm["MPC_Z_VEL_MAX_UP"] * OVERSHOOT
    assert down <= prm["MPC_Z_VEL_MAX_DN"] * OVERSHOOT
    assert abs(touch - prm["MPC_LAND_SPEED"]) <= LAND_SPEED_TOL_M_S
    assert max(-m.z for m in flown) > 4.5 and max(m.x for m in flown) > 4.5 and max(m.y for m in flown) > 9.5
    texts = [(s, t) for _, s, t in c.texts]
    assert any(t == "Landing detected" for _, t in texts), texts
    assert not any(s <= M.MAV_SEVERITY_CRITICAL for s, _ in texts), texts
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and not c.armed(), 60, "auto-disarm after the landing")


def test_a_kill_in_the_air_is_a_crash_reported_as_one_and_respawns_at_home(svc):
    c = svc.client
    # The module's service is shared: the steps test above ends landed in OFFBOARD, where PX4 (and this
    # vehicle) refuse to arm without an offboard signal. A pilot first switches to a mode that arms.
    c.wait_type("HEARTBEAT", 10)
    assert c.set_mode("LOITER").result == M.MAV_RESULT_ACCEPTED
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and c.mode() == "LOITER", 10, "LOITER before arming")
    arm, takeoff = c.commands((M.MAV_CMD_COMPONENT_ARM_DISARM, 1),
                              (M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME_ALT + 8.0))
    assert arm.result == M.MAV_RESULT_ACCEPTED and takeoff.result == M.MAV_RESULT_ACCEPTED, (arm, takeoff)
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and c.mode() == "LOITER" and c.armed()
           and abs(c.last["LOCAL_POSITION_NED"].z + 8.0) < 0.1, 60, "takeoff to 8 m complete")
    n_texts = len(c.texts)
    # PX4's kill: force-disarm in the air (param2 = 21196)
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196).result == M.MAV_RESULT_ACCEPTED
    crit = c.wait(lambda m: m.get_type() == "STATUSTEXT" and any(
        s == M.MAV_SEVERITY_CRITICAL and "Crash" in t for _, s, t in c.texts[n_texts:]), 60, "the crash STATUSTEXT")
    assert crit is not None
    after = [t for _, _, t in c.texts[n_texts:]]
    crash = next(t for t in after if "Crash" in t)
    print(f"crash text: {crash!r}")
    assert "impact" in crash and "TR_CRASH_SPEED" in crash and "Respawning" in crash, crash
    assert "Landing detected" not in after, after
    # respawned: landed and disarmed at home
    t_crash = c.t_ms
    c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms > t_crash + 500, 30, "a later position")
    lpn = c.last["LOCAL_POSITION_NED"]
    assert math.hypot(lpn.x, lpn.y) < 0.05 and abs(lpn.z) < 0.05, lpn
    c.wait_type("HEARTBEAT", 5)
    assert not c.armed()
    assert c.wait_type("EXTENDED_SYS_STATE", 5).landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert svc.alive()
