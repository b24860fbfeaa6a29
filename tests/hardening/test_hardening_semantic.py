"""Issue 5, semantic abuse: well-formed messages that mean something wrong.

One service process (subprocess, --speedup 20), a pymavlink client on a real UDP socket.
Each case checks the documented answer (docs/mavlink.md, the service's module docs):

* REQUEST_MESSAGE for every message id of the dialect (and ids that do not exist): a
  COMMAND_ACK for each; ACCEPTED ones are followed by that message, the rest UNSUPPORTED;
* commands with NaN, ±Inf or absurd parameters: exactly one honest COMMAND_ACK each, never
  ACCEPTED for a value that cannot be flown, and a flying vehicle keeps flying;
* mode changes in every order: each ACK agrees with the next HEARTBEAT;
* arming while flying is harmless, disarming in the air is refused;
* setpoints addressed to another system are ignored;
* a PARAM_SET storm: every PARAM_SET of a known name is answered, the last good value wins;
* mission uploads that stop halfway or send items out of order: the previous mission stays.
"""

from __future__ import annotations

import itertools
import math
import time

import pytest
from pymavlink import mavutil

from support.missions import item, upload
from support.pilot import HOME_ALT_M, arm_and_takeoff

M = mavutil.mavlink
#: a speed-up the Python client keeps up with on a loaded machine (the API link: ~430 messages per vehicle s)
SPEEDUP = 10
RESULTS = {M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_DENIED,
           M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_FAILED}
REPORT: list[str] = []


SERVICE = dict(speedup=SPEEDUP)  # the module's service (conftest ``svc``)


@pytest.fixture(scope="module", autouse=True)
def _heartbeat_20_hz_and_report(svc):
    svc.client.set_interval(M.MAVLINK_MSG_ID_HEARTBEAT, 20)  # see mode changes quickly
    yield
    print("\n".join(["", "semantic abuse:", *REPORT]))


def _no_exception_logged(svc) -> None:
    log = svc.log()
    assert "Traceback" not in log and "Internal error" not in log, log[-3000:]
    assert svc.alive()


def _next_heartbeat(c):
    t = c.t_ms
    return c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and c.t_ms > t, 10,
                  "a fresh HEARTBEAT")


# ------------------------------------------------------------------ REQUEST_MESSAGE, every id
def test_request_message_for_every_id(svc):
    c = svc.client
    ids = sorted(M.mavlink_map) + [1 << 20, 9999, 65535]
    accepted, unsupported = [], []
    for mid in ids:
        c.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, mid, 0, 0, 0, 0, 0, 0)
        ack = c.wait_type("COMMAND_ACK", 5, lambda m: m.command == M.MAV_CMD_REQUEST_MESSAGE)
        if ack.result == M.MAV_RESULT_ACCEPTED:
            accepted.append(mid)
            # the message itself follows the ACK
            c.wait(lambda m: m.get_msgId() == mid, 5, f"message {mid} after its ACK")
        else:
            assert ack.result == M.MAV_RESULT_UNSUPPORTED, (mid, ack)
            unsupported.append(mid)
    for bad in (math.nan, math.inf, -math.inf, -1, 1e30):
        assert c.command(M.MAV_CMD_REQUEST_MESSAGE, bad).result == M.MAV_RESULT_UNSUPPORTED, bad
    # what a ground station asks for at connection is among the accepted ones
    for mid in (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_HEARTBEAT,
                M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        assert mid in accepted
    REPORT.append(f"  REQUEST_MESSAGE: {len(ids) + 5} ids asked, {len(accepted)} answered with the message, "
                  f"{len(unsupported) + 5} UNSUPPORTED, 0 unanswered")
    _no_exception_logged(svc)


# ------------------------------------------------------------------ NaN, Inf and absurd parameters
BAD_VALUES = (math.nan, math.inf, -math.inf, 1e30, -1e30, 3.4e38)
COMMANDS = (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_DO_REPOSITION,
            M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_SET_MISSION_CURRENT,
            M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_DO_SET_HOME,
            M.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 31999, 65535)


def _ack_for(c, cmd, params, as_int=False):
    if as_int:
        x = y = 0
        c.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, cmd, 0, 0, *params[:4],
                               x, y, params[6] if math.isfinite(params[6]) else params[6])
    else:
        c.mav.command_long_send(1, 1, cmd, 0, *params)
    return c.wait_type("COMMAND_ACK", 5, lambda m: m.command == cmd)


def test_nan_inf_and_absurd_parameters_while_landed(svc):
    """Disarmed on the ground: every command x every bad value in every parameter slot."""
    c = svc.client
    n = 0
    results = {}
    for cmd in COMMANDS:
        for bad in BAD_VALUES:
            for slot in (0, 1, 2, 3, 4, 5, 6, None):  # one slot bad, or all of them
                params = [bad] * 7 if slot is None else [0.0] * 7
                if slot is not None:
                    params[slot] = bad
                ack = _ack_for(c, cmd, params)
                assert ack.result in RESULTS
                results[ack.result] = results.get(ack.result, 0) + 1
                n += 1
                if ack.result == M.MAV_RESULT_ACCEPTED and c.armed():
                    # nothing absurd may arm a vehicle; put it back as it was
                    pytest.fail(f"command {cmd} with {params} armed the vehicle")
    assert not c.armed()
    # SET_MESSAGE_INTERVAL(HEARTBEAT, 1e30 µs) was a legal request (ACCEPTED): restore the rate
    c.set_interval(M.MAVLINK_MSG_ID_HEARTBEAT, 20)
    names = {k: mavutil.mavlink.enums["MAV_RESULT"][k].name[len("MAV_RESULT_"):] for k in results}
    REPORT.append(f"  bad parameters, landed: {n} commands, answers " +
                  ", ".join(f"{names[k]} {v}" for k, v in sorted(results.items())) + ", 0 unanswered")
    _no_exception_logged(svc)


def test_absurd_parameters_do_not_move_a_flying_vehicle(svc):
    c = svc.client
    # the landed abuse legitimately left it in a mode it was sent to (TAKEOFF/LAND/RTL with
    # NaN = default parameters): back to a hold, then fly
    assert c.set_mode("LOITER").result == M.MAV_RESULT_ACCEPTED
    arm_and_takeoff(c, 3.0)
    lpn = c.last["LOCAL_POSITION_NED"]
    here = (lpn.x, lpn.y, lpn.z)
    cases = []
    for bad in (math.inf, -math.inf, 1e30, -1e30):
        cases += [
            (M.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, math.nan, math.nan, math.nan, bad]),
            (M.MAV_CMD_DO_REPOSITION, [-1, 0, 0, math.nan, bad, bad, HOME_ALT_M + 3.0]),
            (M.MAV_CMD_DO_REPOSITION, [-1, 0, 0, math.nan, math.nan, math.nan, bad]),
            (M.MAV_CMD_DO_REPOSITION, [bad, 0, 0, math.nan, math.nan, math.nan, math.nan]),
            (M.MAV_CMD_DO_CHANGE_SPEED, [1, bad, -1, 0, 0, 0, 0]),
            (M.MAV_CMD_DO_SET_MODE, [M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, bad, bad, 0, 0, 0, 0]),
            (M.MAV_CMD_COMPONENT_ARM_DISARM, [bad, 0, 0, 0, 0, 0, 0]),
            (M.MAV_CMD_COMPONENT_ARM_DISARM, [0, bad, 0, 0, 0, 0, 0]),
            (M.MAV_CMD_MISSION_START, [bad, bad, 0, 0, 0, 0, 0]),
            (M.MAV_CMD_DO_SET_MISSION_CURRENT, [bad, 0, 0, 0, 0, 0, 0]),
        ]
    for cmd, params in cases:
        ack = _ack_for(c, cmd, params)
        assert ack.result in RESULTS - {M.MAV_RESULT_ACCEPTED} or (
            cmd == M.MAV_CMD_DO_REPOSITION and params[4] != params[4]), (cmd, params, ack)  # NaN = stay
    _next_heartbeat(c)
    c.wait_sim(c.t_ms + 3000)
    lpn = c.last["LOCAL_POSITION_NED"]
    assert c.armed() and c.mode() == "LOITER"
    assert math.dist(here, (lpn.x, lpn.y, lpn.z)) < 0.05, (here, lpn)
    REPORT.append(f"  bad parameters, flying: {len(cases)} commands, none accepted a value that cannot be "
                  f"flown, position held within 5 cm")
    _no_exception_logged(svc)


# ------------------------------------------------------------------ arming while flying
def test_arming_while_flying_is_harmless_and_disarm_in_the_air_is_refused(svc):
    c = svc.client
    assert c.armed() and c.last["LOCAL_POSITION_NED"].z < -2.5
    z0 = c.last["LOCAL_POSITION_NED"].z
    for _ in range(5):
        ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED)
    ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == M.MAV_RESULT_DENIED
    _next_heartbeat(c)
    c.wait_sim(c.t_ms + 2000)
    assert c.armed() and abs(c.last["LOCAL_POSITION_NED"].z - z0) < 0.05
    REPORT.append("  arm x5 while flying, disarm in the air: still armed and holding (disarm DENIED)")
    _no_exception_logged(svc)


# ------------------------------------------------------------------ setpoints for other systems
def test_setpoints_for_another_system_are_ignored(svc):
    c = svc.client
    lpn = c.last["LOCAL_POSITION_NED"]
    here = (lpn.x, lpn.y, -3.0)
    next_sp = c.t_ms
    until = c.t_ms + 1000
    c.stream_setpoints()  # the stream outlives this process's hiccups (support/setpoint_streamer.py)
    while c.t_ms < until:  # a stream, so OFFBOARD is allowed
        if c.t_ms >= next_sp:
            c.send_position_target(*here)
            next_sp += 50
        c.recv(0.1)
    assert c.set_mode("OFFBOARD").result == M.MAV_RESULT_ACCEPTED
    foreign = 0
    until = c.t_ms + 5000
    while c.t_ms < until:
        if c.t_ms >= next_sp:
            c.send_position_target(*here)
            for sysid in (2, 42, 254):  # far away, for other vehicles
                c.mav.set_position_target_local_ned_send(c.t_ms, sysid, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                         here[0] + 10, here[1] + 10, -8, 0, 0, 0, 0, 0, 0, 0, 0)
                c.mav.set_position_target_local_ned_send(c.t_ms, 1, 42, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                         here[0] + 10, here[1] + 10, -8, 0, 0, 0, 0, 0, 0, 0, 0)
                foreign += 2
            next_sp += 50
        m = c.recv(0.1)
        if m is not None and m.get_type() == "LOCAL_POSITION_NED":
            assert math.dist(here, (m.x, m.y, m.z)) < 0.05, m
    assert c.mode() == "OFFBOARD"
    REPORT.append(f"  setpoints for other systems/components: {foreign} sent, all ignored (stayed within 5 cm)")
    # back to a hold for what follows
    assert c.set_mode("LOITER").result == M.MAV_RESULT_ACCEPTED
    c.stop_streaming()
    _no_exception_logged(svc)


# ------------------------------------------------------------------ PARAM_SET storm
def test_param_set_storm(svc):
    c = svc.client
    sets, known = 0, 0
    answers = []
    c.listeners.append(lambda m: m.get_type() == "PARAM_VALUE" and answers.append(m))
    good = [4.0, 5.0, 6.0, 7.0]
    last_good = None
    t0 = time.time()
    for i in range(1500):
        kind = i % 5
        if kind in (0, 1):
            v = good[i % len(good)]
            c.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", v, M.MAV_PARAM_TYPE_REAL32)
            last_good = v
            known += 1
        elif kind == 2:
            c.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", [math.nan, math.inf, -3.0, 1e30][i % 4],
                                 M.MAV_PARAM_TYPE_REAL32)
            known += 1
        elif kind == 3:
            c.mav.param_set_send(1, 1, f"NO_SUCH_{i}".encode(), 1.0, M.MAV_PARAM_TYPE_REAL32)
        else:
            c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 1.0, M.MAV_PARAM_TYPE_REAL32)  # unchanged value
            known += 1
        sets += 1
        if i % 50 == 49:
            c.recv(0.001)
    burst_s = time.time() - t0
    # drain until every known-name PARAM_SET has its PARAM_VALUE
    c.wait(lambda m: len(answers) >= known, 30, f"{known} PARAM_VALUE answers (have {len(answers)})")
    c.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
    pv = c.wait_type("PARAM_VALUE", 5, lambda m: m.param_id == "MPC_XY_CRUISE")
    assert pv.param_value == pytest.approx(last_good)
    c.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 5.0, M.MAV_PARAM_TYPE_REAL32)  # the default again
    c.wait_type("PARAM_VALUE", 5, lambda m: m.param_id == "MPC_XY_CRUISE" and m.param_value == 5.0)
    assert c.armed() and c.mode() == "LOITER"
    REPORT.append(f"  PARAM_SET storm: {sets} sets in {burst_s:.2f} s ({known} known names), {len(answers)} "
                  f"PARAM_VALUE answers, last good value kept; still flying")
    _no_exception_logged(svc)


# ------------------------------------------------------------------ mode changes in every order
def test_mode_changes_in_every_order(svc):
    """Land first, then every ordered pair of modes while landed: each ACK agrees with the
    HEARTBEAT that follows it (ACCEPTED: the new mode; otherwise: the old one)."""
    c = svc.client
    assert c.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and not c.armed(), 60, "landed and disarmed")
    modes = [name for name in mavutil.px4_map]  # every PX4 mode pymavlink knows
    checked = accepted = 0

    def switch(name):
        nonlocal checked, accepted
        before = c.mode()
        ack = c.set_mode(name)
        assert ack.result in RESULTS
        hb_mode = mavutil.interpret_px4_mode(_next_heartbeat(c).base_mode, c.last["HEARTBEAT"].custom_mode)
        if ack.result == M.MAV_RESULT_ACCEPTED:
            accepted += 1
            # pymavlink names some PX4 modes two ways (e.g. AUTO.LOITER/LOITER): compare the numbers
            assert mavutil.px4_map[hb_mode][1:] == mavutil.px4_map[name][1:] or hb_mode == name, (name, hb_mode)
        else:
            assert hb_mode == before, (name, ack.result, before, hb_mode)
        checked += 1

    for a, b in itertools.permutations(modes, 2):
        switch(a)
        switch(b)
    # SET_MODE (the message QGC sends, no ACK) changes the mode as well
    base, main, sub = mavutil.px4_map["POSCTL"]
    c.mav.manual_control_send(1, 0, 0, 500, 0, 0)  # POSCTL needs manual control (centred sticks), as PX4 needs RC
    c.mav.set_mode_send(1, base, main << 16 | sub << 24)
    # SET_MODE has no answer: a command sent behind it on the same socket is handled after it, so
    # the HEARTBEAT after that command's ACK shows the new mode, however far this client lags
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
    _next_heartbeat(c)
    _next_heartbeat(c)
    assert c.mode() == "POSCTL", c.mode()
    REPORT.append(f"  mode changes: {checked} switches over {len(modes)} modes in every ordered pair, "
                  f"{accepted} accepted; every ACK agreed with the next HEARTBEAT")
    _no_exception_logged(svc)


# ------------------------------------------------------------------ missions: halfway, out of order


def _mission_count(c) -> int:
    c.mav.mission_request_list_send(1, 1)
    return c.wait_type("MISSION_COUNT", 5).count


def test_mission_uploads_that_stop_halfway_or_arrive_out_of_order(svc):
    c = svc.client
    home = c.wait_type("HOME_POSITION", 10) if "HOME_POSITION" not in c.last else c.last["HOME_POSITION"]
    lat0, lon0 = home.latitude * 1e-7, home.longitude * 1e-7
    items = [item(k, M.MAV_CMD_NAV_WAYPOINT, lat0 + 1e-5 * k, lon0, 3.0) for k in range(4)]
    ack, _ = upload(c, items, expect=None)
    assert ack.type == M.MAV_MISSION_ACCEPTED and _mission_count(c) == 4
    # halfway: two items of five, then silence; the vehicle retries, gives up and keeps the old mission
    t0 = time.time()
    ack, answered = upload(c, items + [items[0]], expect=None, stop_after=2)
    assert answered == 2
    assert ack.type == M.MAV_MISSION_OPERATION_CANCELLED, ack
    # bounded: the vehicle re-requests every RETRY_S and gives up after PROTOCOL_TIMEOUT_S of silence (5 s);
    # the bound leaves a loaded machine room
    assert time.time() - t0 < 60
    assert _mission_count(c) == 4
    # out of order: item 1 first; the vehicle asks again for 0 and the upload completes
    ack, answered = upload(c, items[:3], expect=None, swap=True)
    assert ack.type == M.MAV_MISSION_ACCEPTED and answered == 4
    assert _mission_count(c) == 3
    # an item nobody asked for, with no upload in progress
    c.mav.mission_item_int_send(1, 1, 7, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                0, 0, 0, 0, int(lat0 * 1e7), int(lon0 * 1e7), 3.0, M.MAV_MISSION_TYPE_MISSION)
    assert c.wait_type("MISSION_ACK", 5).type == M.MAV_MISSION_OPERATION_CANCELLED
    assert _mission_count(c) == 3
    REPORT.append("  missions: upload stopped halfway -> OPERATION_CANCELLED, old mission kept; items out of "
                  "order -> re-requested, upload completes; stray item -> OPERATION_CANCELLED")
    _no_exception_logged(svc)
