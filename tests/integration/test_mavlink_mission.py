"""Issue 3, item 5 (missions) and the crash respawn: real service subprocesses, pymavlink clients."""

from __future__ import annotations

import math

import pymap3d
import pytest

from support.missions import item, upload
from support.service import ServiceProc

from pymavlink.dialects.v20 import common as M  # noqa: E402  (the dialect the service speaks)
HOME = (47.397742, 8.545594, 488.0)


# The module's service (conftest ``svc``) streams only what these tests read. The API profile at
# --speedup 40 is ~23 000 messages a wall second, more than this Python client parses beside two
# busy processes: its backlog grew past the 5 s the tests give a MISSION_ACK, and past the
# vehicle's own 5 s upload time-out ("Fence upload timed out").
SERVICE = dict(speedup=40, profile="minimal")
#: what the tests read, at the API profile's rates (the rest of the minimal profile: HEARTBEAT 1 Hz)
STREAMS_HZ = {M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0, M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0}


@pytest.fixture(autouse=True)
def _streams(request):
    if "svc" in request.fixturenames:
        c = request.getfixturevalue("svc").client
        for msgid, hz in STREAMS_HZ.items():
            c.set_interval(msgid, hz)


def test_mission_upload_download_fly_and_every_item_reached(svc):
    c = svc.client
    # four waypoints around a 10 m square at 4 m, after a takeoff; then land
    pts = []
    for (e, n) in ((10, 0), (10, 10), (0, 10), (0, 0)):
        lat, lon, _ = pymap3d.enu2geodetic(e, n, 0, *HOME)
        pts.append((lat, lon))
    items = [item(0, M.MAV_CMD_NAV_TAKEOFF, rel_alt_m=4.0)]
    items += [item(i + 1, M.MAV_CMD_NAV_WAYPOINT, lat, lon, 4.0) for i, (lat, lon) in enumerate(pts)]
    items += [item(5, M.MAV_CMD_NAV_LAND, *pts[-1], 0.0)]
    # a refused upload first: an unsupported command keeps the (empty) mission
    bad = [item(0, M.MAV_CMD_NAV_TAKEOFF, rel_alt_m=4.0), item(1, 31000, *pts[0], 4.0)]
    upload(c, bad, expect=M.MAV_MISSION_UNSUPPORTED)
    assert any("command 31000 is not supported" in t for _, _, t in c.texts)
    assert upload(c, items)[1] == len(items)

    # download gives back what was uploaded (PX4: home is not item 0)
    c.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert c.wait_type("MISSION_COUNT", 5).count == len(items)
    for i in range(len(items)):
        c.mav.mission_request_int_send(1, 1, i, M.MAV_MISSION_TYPE_MISSION)
        got = c.wait_type("MISSION_ITEM_INT", 5, lambda m, i=i: m.seq == i)
        assert (got.command, got.x, got.y, got.z) == (items[i].command, items[i].x, items[i].y,
                                                       pytest.approx(items[i].z))
    c.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)

    # fly it: AUTO.MISSION, arm; every MISSION_ITEM_REACHED in order
    reached = []
    c.listeners.append(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and reached.append(m.seq))
    assert c.set_mode("MISSION").result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    positions = {}

    def at_waypoint(m):
        if m.get_type() == "MISSION_ITEM_REACHED" and 1 <= m.seq <= 4:
            lpn = c.last["LOCAL_POSITION_NED"]
            positions[m.seq] = (lpn.x, lpn.y, lpn.z)
        return m.get_type() == "HEARTBEAT" and not c.armed() and reached[-1:] == [5]

    c.wait(at_waypoint, 60, "mission flown, landed and disarmed")
    assert reached == [0, 1, 2, 3, 4, 5]
    for seq, (e, n) in zip(range(1, 5), ((10, 0), (10, 10), (0, 10), (0, 0))):
        x, y, z = positions[seq]  # NED
        assert math.hypot(x - n, y - e) < 2.0 and abs(z + 4.0) < 1.0, (seq, positions[seq])
    cur = c.wait_type("MISSION_CURRENT", 5)
    assert cur.total == len(items)
    assert any("Mission finished" in t for _, _, t in c.texts)

    # clear: MISSION_ACK accepted, then the count is 0
    c.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert c.wait_type("MISSION_ACK", 5).type == M.MAV_MISSION_ACCEPTED
    c.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert c.wait_type("MISSION_COUNT", 5).count == 0
    assert c.set_mode("LOITER").result == M.MAV_RESULT_ACCEPTED
    assert c.set_mode("MISSION").result == M.MAV_RESULT_DENIED  # no mission loaded


def test_reposition_then_rtl(svc):
    c = svc.client
    arm, takeoff = c.commands((M.MAV_CMD_COMPONENT_ARM_DISARM, 1),  # back to back: see Client.commands
                              (M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME[2] + 3))
    assert arm.result == M.MAV_RESULT_ACCEPTED and takeoff.result == 0, (arm, takeoff)
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and c.mode() == "LOITER", 30, "hold after takeoff")
    lat, lon, _ = pymap3d.enu2geodetic(-6.0, 8.0, 0, *HOME)  # 6 m west, 8 m north
    c.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, math.nan,
                           int(round(lat * 1e7)), int(round(lon * 1e7)), HOME[2] + 5)
    assert c.wait_type("COMMAND_ACK", 5, lambda m: m.command == M.MAV_CMD_DO_REPOSITION).result == 0
    c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and math.hypot(m.x - 8, m.y + 6) < 0.1
           and abs(m.z + 5) < 0.1, 30, "at the reposition target")
    assert c.mode() == "LOITER"
    assert c.set_mode("RTL").result == M.MAV_RESULT_ACCEPTED
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and not c.armed(), 60, "RTL landed and disarmed")
    lpn = c.last["LOCAL_POSITION_NED"]
    assert math.hypot(lpn.x, lpn.y) < 0.2 and lpn.z > -0.05


def test_red_gait_crash_is_reported_and_the_vehicle_respawns(tmp_path):
    s = ServiceProc(tmp_path, "--gait", "gait2", speedup=40, profile="minimal")
    try:
        c = s.client
        s.up()
        # honest pre-arm check: the red gait cannot hover under the sign-fixed saturation
        ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == M.MAV_RESULT_DENIED
        assert any("cannot hover" in t for _, _, t in c.texts)
        ss_ack = c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYS_STATUS)
        assert ss_ack.result == 0
        assert not c.wait_type("SYS_STATUS", 5).onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
        # forced, it flies the paper's red-gait failure: reported, and the service lives on
        arm, takeoff = c.commands((M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196),  # back to back: see Client.commands
                                  (M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME[2] + 3))
        assert arm.result == M.MAV_RESULT_ACCEPTED and takeoff.result == M.MAV_RESULT_ACCEPTED, (arm, takeoff)
        c.wait(lambda m: m.get_type() == "STATUSTEXT" and any("Crash" in t for _, _, t in c.texts[-3:]), 30,
               "the crash report")
        crash = [(sev, t) for _, sev, t in c.texts if "Crash" in t][0]
        # the red gait loses control either in the air (the core's LOST_CONTROL: saturation) or,
        # since the take-off is jerk-limited (issue 9) and so leaves the ground slowly, while still
        # on it, as a tip-over beyond MPC_TILTMAX_AIR (the crash detector): which comes first
        # depends on how much vehicle time passes between the arm and the take-off, and both are
        # the paper's failure, reported as a crash at CRITICAL with its cause
        assert crash[0] == M.MAV_SEVERITY_CRITICAL
        assert ("LOST_CONTROL" in crash[1] and "saturation" in crash[1]) or \
            ("ground contact" in crash[1] and "MPC_TILTMAX_AIR" in crash[1]), crash
        hb = c.wait_type("HEARTBEAT", 5)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and s.alive()
        c.set_interval(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10)
        lpn = c.wait_type("LOCAL_POSITION_NED", 5)
        assert (lpn.x, lpn.y, lpn.z) == (0.0, 0.0, 0.0)  # landed at home
    finally:
        s.close()


def test_a_fence_upload_sets_the_geofence_bits_and_downloads_back(svc):
    """SYS_STATUS' GEOFENCE: absent without a fence but never "present and unhealthy" (MAVProxy's
    "fence breach"); present, enabled and healthy once a fence is uploaded (issue 9)."""
    c = svc.client
    bit = M.MAV_SYS_STATUS_GEOFENCE

    def sys_status():
        assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYS_STATUS).result == 0
        return c.wait_type("SYS_STATUS", 5)
    s = sys_status()
    assert not s.onboard_control_sensors_present & bit and s.onboard_control_sensors_health & bit
    lat, lon, _ = pymap3d.enu2geodetic(0, 0, 0, *HOME)
    fence = [M.MAVLink_mission_item_int_message(1, 1, 0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                                                0, 1, 50.0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), 0,
                                                M.MAV_MISSION_TYPE_FENCE)]
    upload(c, fence, mission_type=M.MAV_MISSION_TYPE_FENCE)
    s = sys_status()
    assert s.onboard_control_sensors_present & s.onboard_control_sensors_enabled & s.onboard_control_sensors_health & bit
    c.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_FENCE)
    assert c.wait_type("MISSION_COUNT", 5, lambda m: m.mission_type == M.MAV_MISSION_TYPE_FENCE).count == 1
    c.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_FENCE)
    assert c.wait_type("MISSION_ACK", 5).type == M.MAV_MISSION_ACCEPTED
    assert not sys_status().onboard_control_sensors_present & bit


def test_do_land_start_flies_the_missions_landing_sequence(svc):
    """MAVProxy's ``land`` sends MAV_CMD_DO_LAND_START: PX4 jumps to the mission's landing
    sequence in AUTO.MISSION; without one it is denied with the reason (issue 9)."""
    c = svc.client
    c.texts.clear()
    c.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    c.wait_type("MISSION_ACK", 5, lambda m: m.mission_type == M.MAV_MISSION_TYPE_MISSION)
    ack = c.command(M.MAV_CMD_DO_LAND_START)
    assert ack.result == M.MAV_RESULT_DENIED
    c.wait(lambda m: any("no landing sequence" in t for _, _, t in c.texts), 5, "the reason")
    far = pymap3d.enu2geodetic(0, 40, 0, *HOME)[:2]
    near = pymap3d.enu2geodetic(3, 0, 0, *HOME)[:2]
    items = [item(0, M.MAV_CMD_NAV_TAKEOFF, rel_alt_m=4.0), item(1, M.MAV_CMD_NAV_WAYPOINT, *far, 4.0),
             item(2, M.MAV_CMD_DO_LAND_START, frame=M.MAV_FRAME_MISSION), item(3, M.MAV_CMD_NAV_WAYPOINT, *near, 4.0),
             item(4, M.MAV_CMD_NAV_LAND, *near, 0.0)]
    upload(c, items)
    assert c.set_mode("LOITER").result == M.MAV_RESULT_ACCEPTED
    arm, takeoff = c.commands((M.MAV_CMD_COMPONENT_ARM_DISARM, 1),
                              (M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME[2] + 4))
    assert arm.result == M.MAV_RESULT_ACCEPTED and takeoff.result == M.MAV_RESULT_ACCEPTED
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and c.mode() == "LOITER", 30, "hold after takeoff")
    reached = []
    c.listeners.append(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and reached.append(m.seq))
    assert c.command(M.MAV_CMD_DO_LAND_START).result == M.MAV_RESULT_ACCEPTED
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and not c.armed(), 90, "the landing sequence flown and disarmed")
    assert reached and reached[0] == 2 and reached[-1] == 4 and 1 not in reached, reached  # the far one skipped
    lpn = c.last["LOCAL_POSITION_NED"]
    assert math.hypot(lpn.x - 0.0, lpn.y - 3.0) < 0.5, lpn  # landed at the sequence's LAND (3 m east)
