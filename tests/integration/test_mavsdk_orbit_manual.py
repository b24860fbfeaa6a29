"""The stock MAVSDK-Python examples do_orbit.py and manual_control.py, flown with the real
``mavsdk`` package against the real service (the same harness and rules as
test_mavsdk_examples.py: udpin on a free port, the examples' sleeps in vehicle time, every wait
bounded), and PX4's RC loss (COM_RC_LOSS_T, NAV_RCL_ACT) when the manual input stops.

What differs from running the files, and why: manual_control.py loops forever over random
stick inputs; here the loop runs ``MANUAL_LOOP_S`` of vehicle time with a seeded ``random`` so a
failure repeats; then the input stops, as when a joystick is unplugged.

Speed-up 2: the manual example sends a stick input every 0.1 s (here vehicle time); a starved
client on the loaded 2-core machine must still beat COM_RC_LOSS_T = 0.5 s of vehicle time
between inputs.
"""

from __future__ import annotations

import asyncio
import math
import random

from mavsdk.action import OrbitYawBehavior
from mavsdk.telemetry import FlightMode
from pymavlink.dialects.v20 import common as mav

from support.mavsdk_session import MavsdkSession
from tiltrotor_sitl.core.geodesy import Home, LocalGeodetic

SPEEDUP = 2
BAD = ("CRITICAL:", "EMERGENCY:", "Internal error", "Traceback")
#: do_orbit.py's centre
ORBIT_LAT, ORBIT_LON = 47.398036222362471, 8.5450146439425509
#: the flown radius is judged within this of the commanded one, over a full revolution [ours]
RADIUS_TOL_M = 0.5
MANUAL_LOOP_S = 20.0
#: manual_control.py's test set: [roll, pitch, throttle, yaw] as passed to set_manual_control_input
MANUAL_INPUTS = [[0, 0, 0.5, 0], [-1, 0, 0.5, 0], [1, 0, 0.5, 0], [0, -1, 0.5, 0], [0, 1, 0.5, 0],
                 [0, 0, 0.5, -1], [0, 0, 0.5, 1], [0, 0, 1, 0], [0, 0, 0, 0]]


def _run(tmp_path, flow, *args: str):
    async def main():
        async with MavsdkSession(tmp_path, *args, speedup=SPEEDUP) as s:
            out = await flow(s)
            assert s.alive(), s.log()[-2000:]
            log = s.log()
            assert not any(b in log for b in BAD), log[-3000:]
            return out
    return asyncio.run(main())


def test_do_orbit_flies_the_commanded_circle_and_reports_orbit_execution_status(tmp_path):
    async def flow(s):
        await s.healthy()
        position = await s.first(s.drone.telemetry.position(), lambda p: True, "position")
        home = await s.first(s.drone.telemetry.home(), lambda h: True, "home")
        orbit_height = position.absolute_altitude_m + 10
        await s.drone.action.arm()
        await s.drone.action.takeoff()
        await s.sleep(10)
        await s.drone.action.do_orbit(radius_m=10, velocity_ms=2,
                                      yaw_behavior=OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                      latitude_deg=ORBIT_LAT, longitude_deg=ORBIT_LON,
                                      absolute_altitude_m=orbit_height)
        t_cmd = s.t_us
        samples = []

        async def track():
            async for pv in s.drone.telemetry.position_velocity_ned():  # LOCAL_POSITION_NED
                samples.append((s.t_us, pv.position.north_m, pv.position.east_m, -pv.position.down_m))
        task = asyncio.ensure_future(track())
        await s.sleep(30)
        # the harness's own link asks for PX4's orbit report (the minimal link streams nothing unasked)
        c = s.svc.client
        c.set_interval(mav.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS, 2.0)
        status = c.wait_type("ORBIT_EXECUTION_STATUS", 30)
        mode = await s.first(s.drone.telemetry.flight_mode(), lambda m: True, "flight mode")
        await s.sleep(30)  # the example's 60 s
        task.cancel()
        await s.drone.action.return_to_launch()
        await s.first(s.drone.telemetry.flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH, "RTL")
        return home, orbit_height, t_cmd, samples, status, mode

    home, orbit_height, t_cmd, samples, status, mode = _run(tmp_path, flow)
    geo = LocalGeodetic(Home(home.latitude_deg, home.longitude_deg, home.absolute_altitude_m))
    ce, cn, _ = geo.geodetic_to_enu(ORBIT_LAT, ORBIT_LON, orbit_height)
    # judged over the last 30 s of the orbit (vehicle time): the approach (~45 m at MPC_XY_CRUISE)
    # and the speed ramp are over; 30 s at 2 m/s is 0.95 of a revolution of 10 m
    window = [(n, e, u) for t, n, e, u in samples if t >= t_cmd + 30_000_000]
    assert len(window) > 100, len(window)
    radii = [math.hypot(n - cn, e - ce) for n, e, _ in window]
    print(f"\n[orbit] flown radius over 30 s of vehicle time: {min(radii):.3f} .. {max(radii):.3f} m (commanded 10)")
    assert max(abs(r - 10.0) for r in radii) < RADIUS_TOL_M, (min(radii), max(radii))
    bearings = [math.atan2(e - ce, n - cn) for n, e, _ in window]
    swept = sum(abs(math.remainder(b1 - b0, math.tau)) for b0, b1 in zip(bearings, bearings[1:]))
    assert swept > 0.8 * math.tau  # it goes round (2 m/s on 10 m: 0.2 rad/s)
    assert max(abs(u - (orbit_height - home.absolute_altitude_m)) for *_, u in window) < 0.5
    assert status.radius == 10.0 and status.frame == mav.MAV_FRAME_GLOBAL
    assert abs(status.x * 1e-7 - ORBIT_LAT) < 1e-6 and abs(status.y * 1e-7 - ORBIT_LON) < 1e-6
    assert abs(status.z - orbit_height) < 0.01
    assert mode != FlightMode.HOLD, mode  # PX4 reports an orbit as POSCTL main mode, ORBIT sub mode


def test_manual_control_example_flies_posctl_and_losing_it_is_px4s_rc_loss(tmp_path):
    rng = random.Random(9)

    async def flow(s):
        await s.healthy()
        mc = s.drone.manual_control
        await mc.set_manual_control_input(float(0), float(0), float(0.5), float(0))
        await s.drone.action.arm()
        await s.drone.action.takeoff()
        await s.sleep(5)
        await mc.set_manual_control_input(float(0), float(0), float(0.5), float(0))
        track, modes = [], []

        async def follow():  # in the background: the example's loop must not wait on telemetry
            async for pv in s.drone.telemetry.position_velocity_ned():
                track.append((pv.position.north_m, pv.position.east_m))

        async def follow_mode():
            async for m in s.drone.telemetry.flight_mode():
                modes.append(m)

        async def follow_text():  # STATUSTEXT, stamped with the vehicle clock as MAVSDK sees it
            async for st in s.drone.telemetry.status_text():
                texts.append((s.t_us, st.text))
        texts = []
        tasks = [asyncio.ensure_future(follow()), asyncio.ensure_future(follow_mode()),
                 asyncio.ensure_future(follow_text())]
        await mc.start_position_control()
        start = s.t_us
        n0 = len(track)
        while s.t_us < start + MANUAL_LOOP_S * 1e6:
            roll, pitch, throttle, yaw = (float(v) for v in rng.choice(MANUAL_INPUTS))
            await mc.set_manual_control_input(roll, pitch, throttle, yaw)
            last_sent = s.t_us  # the vehicle clock as the client sees it when the input left
            await s.sleep(0.1)
        for t in tasks[:2]:
            t.cancel()
        moved = max(math.hypot(n - track[n0][0], e - track[n0][1]) for n, e in track[n0:])
        still = modes[-1]
        # the input stops: hold after COM_RC_LOSS_T, return (NAV_RCL_ACT 2) COM_FAIL_ACT_T later
        stop = last_sent
        await s.first(s.drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, "the RC-loss hold")
        t_hold = s.t_us
        await s.first(s.drone.telemetry.flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH, "the RC-loss RTL")
        t_rtl = s.t_us
        tasks[2].cancel()
        return still, moved, stop, t_hold, t_rtl, texts, s.log()

    still, moved, stop, t_hold, t_rtl, texts, log = _run(tmp_path, flow, "--param", "COM_RC_LOSS_T=0.5",
                                                   "--param", "COM_FAIL_ACT_T=5")
    assert still == FlightMode.POSCTL, still  # the sticks kept it in POSCTL: no loss while they came
    assert moved > 1.0, moved  # full-stick inputs moved it
    assert "Failsafe: manual control lost for COM_RC_LOSS_T = 0.5 s" in log, log[-3000:]
    # vehicle time (MAVSDK's clock: HIGHRES_IMU at 50 Hz on the API link).  The failsafe texts
    # come at once; the modes with HEARTBEAT at 1 Hz, so they are seen up to 1 s after the change
    t_lost = next(t for t, x in texts if "manual control lost" in x)
    t_return = next(t for t, x in texts if "returning (NAV_RCL_ACT 2)" in x)
    print(f"\n[rc-loss] after the last input: failsafe text {(t_lost - stop) / 1e6:.3f} s, hold seen "
          f"{(t_hold - stop) / 1e6:.2f} s, return text {(t_return - stop) / 1e6:.3f} s, RTL seen "
          f"{(t_rtl - stop) / 1e6:.2f} s (COM_RC_LOSS_T 0.5 s, COM_FAIL_ACT_T 5 s)")
    # the lower bounds allow the client's clock to lag the vehicle's by one IMU sample and a hop
    assert 0.45 <= (t_lost - stop) / 1e6 <= 0.5 + 0.3
    assert 5.45 <= (t_return - stop) / 1e6 <= 5.5 + 0.3
    assert t_hold >= t_lost - 50_000 and t_rtl >= t_return - 50_000
