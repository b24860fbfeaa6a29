"""The stock MAVSDK-Python examples, flown with the real ``mavsdk`` package (3.x, its bundled
mavsdk_server) against the real service.

Each test is one example's flow and values, read from mavlink/MAVSDK-Python ``examples/``:
takeoff_and_land, telemetry (GPS info included), firmware_version, goto, all_params,
offboard_position_velocity_ned, offboard_velocity_ned, offboard_velocity_body and
offboard_position_ned.  What differs from running the file, and why:

* the connection is ``udpin://127.0.0.1:PORT`` on a free port (the examples' ``udp://:14540``
  is the same listening socket on PX4's port; tests share the machine);
* the examples' ``asyncio.sleep(s)`` are ``s`` seconds of vehicle time (support/mavsdk_session.py),
  so the flight is the example's at any speed-up; every wait is bounded;
* where an example loops forever or only prints, the test ends when what it printed is
  true (goto: the vehicle is at the target) and asserts it.

Speed-up 3: a loaded 2-core machine sustains it, and MAVSDK's 20 Hz (wall) offboard setpoints
stay above PX4's 2 Hz proof of life in vehicle time.
"""

from __future__ import annotations

import asyncio
import math

from mavsdk.info import Version
from mavsdk.offboard import OffboardError, PositionNedYaw, VelocityBodyYawspeed, VelocityNedYaw
from mavsdk.telemetry import FixType, FlightMode

from integration.test_mavsdk_velocity_legs import BODY_LEGS, NED_LEGS
from support.mavsdk_session import MavsdkSession
from tiltrotor_sitl.mavlink.px4_messages import PX4_VERSION, product_version

SPEEDUP = 3
BAD = ("CRITICAL:", "EMERGENCY:", "Internal error", "Traceback")


def _run(tmp_path, flow, *args: str):
    async def main():
        async with MavsdkSession(tmp_path, *args, speedup=SPEEDUP) as s:
            await flow(s)
            assert s.alive(), s.log()[-2000:]
            return s
    return asyncio.run(main())


def _clean(s) -> None:
    log = s.log()
    assert not any(b in log for b in BAD), log[-3000:]


class Track:
    """Highest altitude and furthest NED position seen (telemetry.position_velocity_ned)."""

    def __init__(self, s):
        self.max_up_m = 0.0
        self.max_north_m = -math.inf
        self.task = asyncio.ensure_future(self._run(s))

    async def _run(self, s):
        async for pv in s.drone.telemetry.position_velocity_ned():
            self.max_up_m = max(self.max_up_m, -pv.position.down_m)
            self.max_north_m = max(self.max_north_m, pv.position.north_m)


async def _landed(s) -> None:
    await s.first(s.drone.telemetry.in_air(), lambda a: not a, "landing", timeout=180)


def test_takeoff_and_land(tmp_path):
    async def flow(s):
        await s.healthy()
        track = Track(s)
        await s.drone.action.arm()
        await s.drone.action.takeoff()
        await s.sleep(5)
        await s.drone.action.land()
        await _landed(s)
        track.task.cancel()
        assert track.max_up_m > 1.5, track.max_up_m  # it took off (MIS_TAKEOFF_ALT 2.5 m)
    _clean(_run(tmp_path, flow))


def test_telemetry_battery_gps_info_in_air_position(tmp_path):
    async def flow(s):
        t = s.drone.telemetry
        battery = await s.first(t.battery(), lambda b: True, "battery")
        gps = await s.first(t.gps_info(), lambda g: True, "GPS info")
        in_air = await s.first(t.in_air(), lambda a: True, "in air")
        pos = await s.first(t.position(), lambda p: True, "position")
        assert 0 < battery.remaining_percent <= 100, battery
        assert gps.fix_type == FixType.FIX_3D and gps.num_satellites > 0, gps
        assert in_air is False
        assert abs(pos.latitude_deg - 47.397742) < 1e-3 and abs(pos.relative_altitude_m) < 0.5, pos
    _clean(_run(tmp_path, flow))


def test_firmware_version_is_px4_with_the_product_as_vendor_version(tmp_path):
    async def flow(s):
        v = await asyncio.wait_for(s.drone.info.get_version(), 60)
        assert (v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch) == PX4_VERSION, v
        # flight_custom_version's first bytes, MAVSDK's "vendor" version: this product's
        assert (v.flight_sw_vendor_major, v.flight_sw_vendor_minor, v.flight_sw_vendor_patch) == product_version()[:3], v
        assert v.flight_sw_version_type == Version.FlightSoftwareVersionType.RELEASE, v
    _clean(_run(tmp_path, flow))


def test_goto(tmp_path):
    target = (47.397606, 8.543060)

    def near(p) -> bool:
        dn = (p.latitude_deg - target[0]) * 111_320.0
        de = (p.longitude_deg - target[1]) * 111_320.0 * math.cos(math.radians(target[0]))
        return math.hypot(dn, de) < 3.0

    async def flow(s):
        await s.healthy()
        home = await s.first(s.drone.telemetry.home(), lambda h: True, "home")
        absolute_altitude = home.absolute_altitude_m
        await s.drone.action.arm()
        await s.drone.action.takeoff()
        await s.sleep(1)
        flying_alt = absolute_altitude + 20.0
        await s.drone.action.goto_location(target[0], target[1], flying_alt, 0)
        there = await s.first(s.drone.telemetry.position(), near, "arrival at the goto target", timeout=240)
        assert abs(there.absolute_altitude_m - flying_alt) < 5.0, there
    _clean(_run(tmp_path, flow))


def test_all_params(tmp_path):
    async def flow(s):
        all_params = await asyncio.wait_for(s.drone.param.get_all_params(), 90)
        names = {p.name for p in all_params.int_params} | {p.name for p in all_params.float_params}
        assert "MPC_XY_VEL_MAX" in {p.name for p in all_params.float_params}, sorted(names)
        assert len(names) == len(all_params.int_params) + len(all_params.float_params) > 20
    _clean(_run(tmp_path, flow))


async def _start_offboard(s, initial) -> None:
    await s.healthy()
    await s.drone.action.arm()
    await initial
    await asyncio.wait_for(s.drone.offboard.start(), 30)  # raises OffboardError if refused


def test_offboard_position_velocity_ned(tmp_path):
    async def flow(s):
        await _start_offboard(s, s.drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0)))
        track = Track(s)
        await s.drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -10.0, 0.0))
        await s.sleep(10)
        await s.drone.offboard.set_position_ned(PositionNedYaw(50.0, 0.0, -10.0, 0.0))
        await s.sleep(20)
        await s.drone.action.land()
        try:
            await s.drone.offboard.stop()
        except OffboardError:
            pass  # the example prints it
        # stop() right after land() is a switch to HOLD, on PX4 too: the example leaves the vehicle
        # hovering where land() had begun (so this test does not wait for a touch-down)
        await s.first(s.drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, "HOLD after stop")
        track.task.cancel()
        assert track.max_up_m > 9.0 and track.max_north_m > 40.0, (track.max_up_m, track.max_north_m)
    _clean(_run(tmp_path, flow))


def test_offboard_velocity_ned_then_body(tmp_path):
    async def flow(s):
        await _start_offboard(s, s.drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)))
        for _, (n, e, d), yaw_deg, secs in NED_LEGS:
            await s.drone.offboard.set_velocity_ned(VelocityNedYaw(n, e, d, yaw_deg))
            await s.sleep(secs)
        await asyncio.wait_for(s.drone.offboard.stop(), 30)
        # offboard_velocity_body.py, from where the first example left the vehicle
        await s.drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await asyncio.wait_for(s.drone.offboard.start(), 30)
        for _, (fwd, right, down), yaw_rate_deg_s, secs in BODY_LEGS:
            await s.drone.offboard.set_velocity_body(VelocityBodyYawspeed(fwd, right, down, yaw_rate_deg_s))
            await s.sleep(secs)
        await asyncio.wait_for(s.drone.offboard.stop(), 30)
        mode = await s.first(s.drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, "HOLD after stop")
        assert mode == FlightMode.HOLD
    _clean(_run(tmp_path, flow))


def test_offboard_position_ned_flies_and_the_service_survives(tmp_path):
    """The 5 m steps (the speed limits are another part: not asserted here)."""
    async def flow(s):
        await _start_offboard(s, s.drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0)))
        track = Track(s)
        for n, e, d, yaw, secs in ((0.0, 0.0, -5.0, 0.0, 10), (5.0, 0.0, -5.0, 90.0, 10),
                                   (5.0, 10.0, -5.0, 90.0, 15), (0.0, 10.0, 0.0, 180.0, 10)):
            await s.drone.offboard.set_position_ned(PositionNedYaw(n, e, d, yaw))
            await s.sleep(secs)
        try:
            await s.drone.offboard.stop()
        except OffboardError:
            pass  # the example prints it (the last step is on the ground)
        track.task.cancel()
        assert track.max_up_m > 4.0 and track.max_north_m > 4.0, (track.max_up_m, track.max_north_m)
    s = _run(tmp_path, flow)
    assert "Traceback" not in s.log() and "Internal error" not in s.log(), s.log()[-3000:]
