"""Issue 3, items 1-4 and 7: one real service process (subprocess, --speedup 25) and a pymavlink
client on a real UDP socket, flying one session in order: connect, parameters, arm, takeoff,
OFFBOARD circle (with bad input thrown at it), land, then the offboard-loss failsafe, then the
.tlog of it all.  The tests share the process (module fixture) and run in file order."""

from __future__ import annotations

import math
import socket
import struct
import subprocess
import sys

import pytest
from pymavlink import mavutil

from support.mavlink_client import circle_ned, circle_ned_pva
from tiltrotor_sitl.service import param_table as vehicle_params

from pymavlink.dialects.v20 import common as M  # noqa: E402  (the dialect the service speaks)
#: a speed-up a Python client streaming setpoints keeps up with on a loaded 2-core machine
#: (the API link's ~430 messages per vehicle second; COM_OF_LOSS_T = 100 ms of wall time)
SPEEDUP = 10
HOME_ALT = 488.0


SERVICE = dict(speedup=SPEEDUP)  # the module's service (conftest ``svc``)


def _errors_during(c, seconds_sim: float):
    """Collect LOCAL_POSITION_NED for a while (sim seconds)."""
    end = c.t_ms + int(seconds_sim * 1000)
    out = []
    c.wait(lambda m: (m.get_type() == "LOCAL_POSITION_NED" and out.append(m)) or c.t_ms >= end, 60)
    return out


# ------------------------------------------------------------------ 1. connect
def test_first_heartbeat_params_and_autopilot_version(svc):
    c = svc.client
    hb = c.wait_type("HEARTBEAT", timeout=10)
    # the first HEARTBEAT within the vehicle's first 2 s (its clock; the wall clock of a loaded
    # machine says nothing about the service: start-up speed is a benchmark's job)
    first_t_ms, _ = c.heartbeats[0]
    assert first_t_ms < 2000, f"first HEARTBEAT at {first_t_ms} ms vehicle time"
    assert hb.get_srcComponent() == 1 and hb.get_srcSystem() == 1
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert c.mode() == "LOITER" and not c.armed()

    # every parameter, with the right count and indices
    got = c.fetch_params()
    count = next(iter(got.values())).param_count
    assert count == len(vehicle_params.TABLE) + 1  # + MAV_SYS_ID
    assert sorted(got) == list(range(count))
    names = {m.param_id for m in got.values()}
    assert {"COM_OF_LOSS_T", "MPC_XY_CRUISE", "TR_GAIT", "TR_KP_XY", "TR_MASS", "MAV_SYS_ID"} <= names
    assert all(len(n) <= 16 for n in names)
    by_name = {m.param_id: m for m in got.values()}
    assert by_name["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    assert by_name["MAV_SYS_ID"].param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", by_name["MAV_SYS_ID"].param_value))[0] == 1  # bytewise

    # AUTOPILOT_VERSION through REQUEST_MESSAGE: ACK and the message
    ack = c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    av = c.wait_type("AUTOPILOT_VERSION", 5)
    for cap in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
        assert av.capabilities & cap
    # an unknown message id: UNSUPPORTED at once (the first request is answered; no retransmission)
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, 9999, attempts=1, timeout=30).result == M.MAV_RESULT_UNSUPPORTED
    # no mission yet: MISSION_COUNT 0
    c.mav.mission_request_list_send(1, 1)
    assert c.wait_type("MISSION_COUNT", 5).count == 0
    # the API link's PX4 streams arrive unprompted
    seen = set()
    c.wait(lambda m: seen.add(m.get_type()) or {"HIGHRES_IMU", "ATTITUDE", "ATTITUDE_QUATERNION", "ODOMETRY",
                                                "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYS_STATUS",
                                                "EXTENDED_SYS_STATE", "TIMESYNC", "HOME_POSITION"} <= seen, 10,
           "the API link's default streams")
    ss = c.last["SYS_STATUS"]
    for bit in (M.MAV_SYS_STATUS_SENSOR_3D_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL, M.MAV_SYS_STATUS_SENSOR_3D_MAG,
                M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_PREARM_CHECK):
        assert ss.onboard_control_sensors_present & bit and ss.onboard_control_sensors_health & bit
    assert c.last["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_ON_GROUND


# ------------------------------------------------------------------ 2 + 4. the circle, with bad input
def _arm_and_takeoff(c, alt=3.0):
    arm, takeoff = c.commands((M.MAV_CMD_COMPONENT_ARM_DISARM, 1),
                              (M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME_ALT + alt))
    assert arm.result == M.MAV_RESULT_ACCEPTED and takeoff.result == M.MAV_RESULT_ACCEPTED, (arm, takeoff)
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and c.mode() == "LOITER" and c.armed()
           and abs(c.last["LOCAL_POSITION_NED"].z + alt) < 0.05, 30, "takeoff complete, holding")


def _service_address(c):
    return next(iter(c.conn.clients))


def test_offboard_circle_tracks_within_5_cm_and_survives_bad_input(svc):
    c = svc.client
    _arm_and_takeoff(c, 3.0)
    c.set_interval(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50)
    # like any script, ask only for what it uses: a Python client that falls behind the stream
    # would send its setpoints for an old time (the vehicle flies them; the test would blame it)
    for mid in (M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                M.MAVLINK_MSG_ID_ODOMETRY, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_TIMESYNC,
                M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, M.MAVLINK_MSG_ID_NAMED_VALUE_INT):
        c.set_interval(mid, -1)
    lpn = c.last["LOCAL_POSITION_NED"]
    radius, omega, alt = 5.0, 0.1, 3.0
    center_enu = (lpn.y - radius, lpn.x)  # the circle starts where the vehicle hovers
    # COM_OF_LOSS_T stays PX4's 1 s.  Each setpoint is stamped with the vehicle clock and carries
    # the circle's acceleration, so a setpoint this client sends late is extrapolated along the
    # circle to second order (p0 + v0 t + a0 t^2 / 2 from its stamp), not along a tangent.
    # PX4's rule: setpoints must be streaming before OFFBOARD is accepted
    assert c.set_mode("OFFBOARD").result == M.MAV_RESULT_DENIED
    # the stream is kept alive by a process of its own (support/setpoint_streamer.py): this loop
    # decides the setpoints, the streamer repeats the last one while this process is off the CPU
    c.stream_setpoints()
    t_start_ms = c.t_ms + 500
    next_sp = c.t_ms
    while c.t_ms < t_start_ms:
        if c.t_ms >= next_sp:
            (n, e, d), _ = circle_ned(0.0, radius, omega, center_enu, alt)
            c.send_position_target(n, e, d)
            next_sp += 50
        c.recv(0.2)
    period = 2 * math.pi / omega
    laps = 2
    samples = []
    bad_done = set()
    random_bytes = bytes(range(256)) * 2
    ok_mode = False
    t_end_ms = t_start_ms + int(laps * period * 1000)
    while c.t_ms < t_end_ms:
        if c.t_ms >= next_sp:
            tau = (c.t_ms - t_start_ms) / 1000.0
            (n, e, d), (vn, ve, vd), acc = circle_ned_pva(max(0.0, tau), radius, omega, center_enu, alt)
            c.send_position_target(n, e, d, vn, ve, vd, mask=0b0000_1100_0000_0000,  # 3072: p, v and a
                                   acc_ned=acc if tau > 0 else (0.0, 0.0, 0.0))
            next_sp += 50
        if not ok_mode and c.t_ms >= t_start_ms:
            assert c.set_mode("OFFBOARD").result == M.MAV_RESULT_ACCEPTED
            ok_mode = True
        tau = (c.t_ms - t_start_ms) / 1000.0
        # ---- 4. bad input during the first lap; the second lap shows the flight is unaffected
        if 10 < tau and "nan" not in bad_done:
            bad_done.add("nan")
            c.send_position_target(math.nan, 0, -3, stream=False)
        if 12 < tau and "frame" not in bad_done:
            bad_done.add("frame")
            c.send_position_target(0, 0, -3, frame=M.MAV_FRAME_GLOBAL, stream=False)
        if 14 < tau and "command" not in bad_done:
            bad_done.add("command")
            c.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        if 16 < tau and "param" not in bad_done:
            bad_done.add("param")
            c.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", -3.0, M.MAV_PARAM_TYPE_REAL32)
        if 18 < tau and "random" not in bad_done:
            bad_done.add("random")
            raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            raw.sendto(random_bytes, _service_address(c))
            raw.sendto(b"\xfd\x09\x00\x00" + bytes(50), _service_address(c))  # a torn v2 header
            raw.close()
        m = c.recv(0.2)
        if m is not None and m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms >= t_start_ms:
            samples.append(m)
    assert bad_done == {"nan", "frame", "command", "param", "random"}

    # ---- the documented answers to the bad input
    texts = [t for _, _, t in c.texts]
    assert any("rejected" in t and "NaN" in t for t in texts), texts
    assert any("rejected" in t and "frame 0 is not supported" in t for t in texts), texts
    assert any("MPC_XY_CRUISE" in t and "refused" in t for t in texts), texts
    # the unknown command got UNSUPPORTED and the refused PARAM_SET the unchanged value
    # (both were consumed by the loop above; ask again to see them)
    assert c.command(31999).result == M.MAV_RESULT_UNSUPPORTED
    c.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", -3.0, M.MAV_PARAM_TYPE_REAL32)
    pv = c.wait_type("PARAM_VALUE", 5, lambda m: m.param_id == "MPC_XY_CRUISE")
    assert pv.param_value == pytest.approx(5.0)
    assert c.mode() == "OFFBOARD" and c.armed()
    assert c.last["SYS_STATUS"].errors_comm >= 1  # the random datagram was counted

    # ---- 2. the last lap is within 5 cm of the commanded circle
    last_lap = [m for m in samples if (m.time_boot_ms - t_start_ms) / 1000.0 >= (laps - 1) * period]
    assert len(last_lap) > 0.9 * 50 * period
    errs = []
    for m in last_lap:
        (n, e, d), _ = circle_ned((m.time_boot_ms - t_start_ms) / 1000.0, radius, omega, center_enu, alt)
        errs.append(math.sqrt((m.x - n) ** 2 + (m.y - e) ** 2 + (m.z - d) ** 2))
    print(f"last lap: {len(errs)} samples, max error {max(errs) * 100:.2f} cm, "
          f"mean {sum(errs) / len(errs) * 100:.2f} cm")
    assert max(errs) < 0.05

    # ---- then land and disarm (COM_DISARM_LAND after touchdown)
    assert c.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    c.stop_streaming()  # landing: the offboard stream has done its job
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and not c.armed(), 40, "auto-disarm after landing")
    assert c.last["LOCAL_POSITION_NED"].z > -0.01
    assert c.wait_type("EXTENDED_SYS_STATE", 5).landed_state == M.MAV_LANDED_STATE_ON_GROUND


# ------------------------------------------------------------------ 3. offboard loss
def test_offboard_loss_holds_then_lands_at_the_documented_times(svc):
    c = svc.client
    c.set_interval(M.MAVLINK_MSG_ID_HEARTBEAT, 50)  # see mode changes to 20 ms
    _arm_and_takeoff(c, 2.5)
    lpn = c.last["LOCAL_POSITION_NED"]
    next_sp = c.t_ms
    stream_until = c.t_ms + 3000
    switched = False
    last_sent = None
    while c.t_ms < stream_until:
        if c.t_ms >= next_sp:
            c.send_position_target(lpn.x, lpn.y, -2.5)
            last_sent = c.t_ms
            next_sp += 50
        if not switched and c.t_ms > stream_until - 2000:
            assert c.set_mode("OFFBOARD").result == M.MAV_RESULT_ACCEPTED
            switched = True
        c.recv(0.2)
    # the stream stops at last_sent (client's view of sim time; the tlog test checks it exactly)
    hold = c.wait(lambda m: m.get_type() == "HEARTBEAT" and c.mode() == "LOITER", 30, "failsafe hold")
    t_hold = c.t_ms
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and c.mode() == "LAND", 30, "failsafe land")
    t_land = c.t_ms
    assert hold.system_status == M.MAV_STATE_CRITICAL  # a failsafe is active
    # COM_OF_LOSS_T = 1.0 s, then COM_FAIL_ACT_T = 5.0 s, in vehicle time: measured exactly from
    # the .tlog below (test_tlog_parses_and_holds_what_was_sent).  Here the client sees both
    # moments late by its own lag behind the vehicle (on a loaded machine, hundreds of ms of
    # vehicle time), so only what lag cannot fake is checked: the hold is not early, the land
    # follows it.
    assert (t_hold - last_sent) / 1000 >= 1.0 - 0.05, (t_hold, last_sent)
    assert t_land > t_hold, (t_land, t_hold)
    assert any("offboard setpoints lost" in t for _, _, t in c.texts)
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and not c.armed(), 40, "landed and disarmed")
    svc.last_setpoint_ms = last_sent


# ------------------------------------------------------------------ 7. the tlog
def test_tlog_parses_and_holds_what_was_sent(svc):
    c = svc.client
    assert svc.stop() == 0
    assert svc.alive() is False
    tlog = svc.out / "flight.tlog"
    mlog = mavutil.mavlink_connection(str(tlog), dialect="common")
    counts: dict[tuple[int, str], int] = {}
    sp_times, hb = [], []
    while True:
        m = mlog.recv_match()
        if m is None:
            break
        key = (m.get_srcSystem(), m.get_type())
        counts[key] = counts.get(key, 0) + 1
        if key == (255, "SET_POSITION_TARGET_LOCAL_NED"):
            sp_times.append(m._timestamp)
        if key == (1, "HEARTBEAT"):
            hb.append((m._timestamp, mavutil.interpret_px4_mode(m.base_mode, m.custom_mode)))
    # what the vehicle sent and what it received are both there
    for t in ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "HIGHRES_IMU", "STATUSTEXT", "COMMAND_ACK",
              "PARAM_VALUE", "AUTOPILOT_VERSION"):
        assert counts.get((1, t), 0) > 0, t
    for t in ("SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG", "PARAM_REQUEST_LIST", "PARAM_SET"):
        assert counts.get((255, t), 0) > 0, t
    assert counts[(1, "PARAM_VALUE")] >= len(vehicle_params.TABLE) + 1
    # timestamps are simulation time: the failsafe hold follows the last setpoint by COM_OF_LOSS_T exactly
    last_sp = max(sp_times)
    first_hold = min(t for t, mode in hb if t > last_sp and mode == "LOITER")
    assert first_hold - last_sp == pytest.approx(1.0, abs=0.021)  # HEARTBEAT at 50 Hz
    # and the failsafe's land COM_FAIL_ACT_T = 5 s after the hold
    first_land = min(t for t, mode in hb if t > first_hold and mode == "LAND")
    assert first_land - first_hold == pytest.approx(5.0, abs=0.021)
    # mavlogdump.py reads it too
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "HEARTBEAT",
                          str(tlog)], capture_output=True, text=True, timeout=120)
    if out.returncode != 0 or "HEARTBEAT" not in out.stdout:
        out = subprocess.run([sys.executable, str(_mavlogdump()), "--types", "HEARTBEAT", str(tlog)],
                             capture_output=True, text=True, timeout=120)
    assert "HEARTBEAT" in out.stdout, out.stderr[-500:]
    # the state table is there and complete up to the stop
    lines = (svc.out / "state.csv").read_text().splitlines()
    assert lines[0].replace('"', "").split(",")[:4] == ["t_s", "x_m", "y_m", "z_m"]
    assert len(lines) > 50 * 100  # 50 Hz over > 100 s of flight
    assert "stopped at t =" in svc.log()


def _mavlogdump():
    import pymavlink
    from pathlib import Path
    for p in (Path(sys.prefix) / "bin" / "mavlogdump.py", Path(pymavlink.__file__).parent / "tools" / "mavlogdump.py"):
        if p.exists():
            return p
    raise AssertionError("mavlogdump.py not found")
