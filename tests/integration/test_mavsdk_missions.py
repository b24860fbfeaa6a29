"""The stock MAVSDK-Python mission examples, flown with the real ``mavsdk`` package (3.x, its
bundled mavsdk_server) against the real service (issue 9): mission, mission_raw,
mission_import and geofence.

As in test_mavsdk_examples.py (which says how a flow differs from running the file: the
connection URL, sleeps in vehicle time, bounded waits), each test is one example's flow and
values, read from mavlink/MAVSDK-Python ``examples/``, then checks what the example prints or
leaves behind.  mission_import uses this repo's QGC plan (tests/data/qgc-example-mission.plan:
the example's own plan has the same shape, takeoff, waypoints with yaw null and RTL in
MAV_FRAME_MISSION; ours adds DO_* items in frame 2, a fence and a rally point).
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

from mavsdk.geofence import FenceType, GeofenceData, Point, Polygon
from mavsdk.mission import MissionItem, MissionPlan
from mavsdk import mission_raw
from mavsdk.telemetry import FlightMode
from mavsdk.offboard import PositionNedYaw

from support.mavsdk_session import MavsdkSession

#: no offboard stream in the mission flows: a higher speed-up is safe; the geofence flow flies
#: offboard, at test_mavsdk_examples.py's 3
SPEEDUP = 5
PLAN = Path(__file__).parent.parent / "data" / "qgc-example-mission.plan"
BAD = ("Internal error", "Traceback")
#: m per degree of latitude near home (the checks below are a few metres wide)
M_PER_DEG = 111_320.0


def _run(tmp_path, flow, speedup=SPEEDUP):
    async def main():
        async with MavsdkSession(tmp_path, speedup=speedup) as s:
            await flow(s)
            assert s.alive(), s.log()[-2000:]
            log = s.log()
            assert not any(b in log for b in BAD), log[-3000:]
    asyncio.run(main())


def _en_m(home, lat, lon) -> tuple[float, float]:
    return ((lon - home.longitude_deg) * M_PER_DEG * math.cos(math.radians(lat)),
            (lat - home.latitude_deg) * M_PER_DEG)


async def _fly_until_landed(s) -> None:
    """The examples' observe_is_in_air: in the air, then on the ground (bounded)."""
    await s.first(s.drone.telemetry.in_air(), lambda a: a, "take-off", timeout=120)
    await s.first(s.drone.telemetry.in_air(), lambda a: not a, "landing", timeout=400)


def _item(lat, lon) -> MissionItem:
    nan = float("nan")
    return MissionItem(lat, lon, 25, 10, True, nan, nan, MissionItem.CameraAction.NONE, nan, nan, nan, nan, nan,
                       MissionItem.VehicleAction.NONE)


def test_mission_example_with_rtl_after_mission(tmp_path):
    async def flow(s):
        progress = []
        task = asyncio.ensure_future(_follow(s.drone.mission.mission_progress(), progress))
        plan = MissionPlan([_item(47.398039859999997, 8.5455725400000002),
                            _item(47.398036222362471, 8.5450146439425509),
                            _item(47.397825620791885, 8.5450092830163271)])
        await s.drone.mission.set_return_to_launch_after_mission(True)  # an RTL with NaN params
        await asyncio.wait_for(s.drone.mission.upload_mission(plan), 60)  # raises MissionError if refused
        await s.healthy()
        home = await s.first(s.drone.telemetry.home(), lambda h: True, "home")
        await s.drone.action.arm()
        await s.drone.mission.start_mission()
        await _fly_until_landed(s)
        task.cancel()
        assert progress and progress[-1].current == progress[-1].total == 3, progress[-3:]
        pos = await s.first(s.drone.telemetry.position(), lambda p: True, "position")
        assert math.hypot(*_en_m(home, pos.latitude_deg, pos.longitude_deg)) < 1.0  # the RTL landed at home
        assert await asyncio.wait_for(s.drone.mission.is_mission_finished(), 30)
    _run(tmp_path, flow)


async def _follow(stream, into: list) -> None:
    async for x in stream:
        into.append(x)


def test_mission_raw_example_beyond_500_m_is_accepted_and_downloaded(tmp_path):
    """The example's two items are 560 m from home: PX4's GF_MAX_HOR_DIST is 0 (off)."""
    async def flow(s):
        nan = float("nan")
        items = [mission_raw.MissionItem(0, 6, 16, 1, 1, 0, 10, 0, nan, int(47.40271757 * 10**7),
                                         int(8.54285027 * 10**7), 30.0, 0),
                 mission_raw.MissionItem(1, 6, 16, 0, 1, 0, 10, 0, nan, int(47.40271757 * 10**7),
                                         int(8.54361892 * 10**7), 30.0, 0)]
        await asyncio.wait_for(s.drone.mission_raw.upload_mission(items), 60)
        got = await asyncio.wait_for(s.drone.mission_raw.download_mission(), 60)
        assert [(i.seq, i.command, i.x, i.y, i.z) for i in got] == [(i.seq, i.command, i.x, i.y, i.z) for i in items]
    _run(tmp_path, flow)


def test_mission_import_of_a_qgc_plan_with_fence_and_rally_flies_and_returns_to_the_rally_point(tmp_path):
    async def flow(s):
        data = await asyncio.wait_for(s.drone.mission_raw.import_qgroundcontrol_mission(str(PLAN)), 30)
        assert len(data.mission_items) == 9 and data.rally_items and data.geofence_items
        await asyncio.wait_for(s.drone.mission_raw.upload_mission(data.mission_items), 60)  # the example ends here
        await asyncio.wait_for(s.drone.mission_raw.upload_geofence(data.geofence_items), 60)
        await asyncio.wait_for(s.drone.mission_raw.upload_rally_points(data.rally_items), 60)
        fence = await asyncio.wait_for(s.drone.mission_raw.download_geofence(), 60)
        rally = await asyncio.wait_for(s.drone.mission_raw.download_rallypoints(), 60)
        assert len(fence) == len(data.geofence_items) and len(rally) == 1
        await s.healthy()
        home = await s.first(s.drone.telemetry.home(), lambda h: True, "home")
        await s.drone.action.arm()
        await s.drone.mission_raw.start_mission()
        await _fly_until_landed(s)
        pos = await s.first(s.drone.telemetry.position(), lambda p: True, "position")
        # RTL_TYPE 0: the rally point (15.8 m east of home) is closer to the last waypoint than home
        e, n = _en_m(home, pos.latitude_deg, pos.longitude_deg)
        re, rn = _en_m(home, rally[0].x * 1e-7, rally[0].y * 1e-7)
        assert math.hypot(e - re, n - rn) < 1.0 and math.hypot(e, n) > 10.0, (e, n, re, rn)
    _run(tmp_path, flow)


def test_geofence_example_then_a_breach_holds_as_gf_action_2(tmp_path):
    async def flow(s):
        home = await s.first(s.drone.telemetry.home(), lambda h: True, "home")
        latitude, longitude = home.latitude_deg, home.longitude_deg
        await s.sleep(1)
        p1 = Point(latitude - 0.0001, longitude - 0.0001)
        p2 = Point(latitude + 0.0001, longitude - 0.0001)
        p3 = Point(latitude + 0.0001, longitude + 0.0001)
        p4 = Point(latitude - 0.0001, longitude + 0.0001)
        polygon = Polygon([p1, p2, p3, p4], FenceType.INCLUSION)
        await asyncio.wait_for(s.drone.geofence.upload_geofence(GeofenceData([polygon], [])), 60)
        # beyond the example (which "does not configure the behaviour"): PX4's default GF_ACTION 2
        assert await asyncio.wait_for(s.drone.param.get_param_int("GF_ACTION"), 30) == 2
        texts = []
        task = asyncio.ensure_future(_follow(s.drone.telemetry.status_text(), texts))
        await s.healthy()
        await s.drone.action.arm()
        await s.drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        await asyncio.wait_for(s.drone.offboard.start(), 30)
        await s.drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0))
        await s.sleep(8)
        await s.drone.offboard.set_position_ned(PositionNedYaw(30.0, 0.0, -5.0, 0.0))  # 11 m is the fence
        await s.first(s.drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, "HOLD on the breach",
                      timeout=120)
        pos = await s.first(s.drone.telemetry.position_velocity_ned(), lambda p: True, "position")
        task.cancel()
        assert 10.0 < pos.position.north_m < 20.0, pos  # held just past the fence, not at the 30 m target
        assert any("Geofence breached" in t.text for t in texts), [t.text for t in texts]
    _run(tmp_path, flow, speedup=3)
