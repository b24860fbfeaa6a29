#!/usr/bin/env python3
"""Fly the paper's circle in OFFBOARD: radius 5 m at 0.1 rad/s (both configurable), N laps.

The story: connect, wait for health, arm, take off, stream position+velocity setpoints at
20 Hz of the vehicle's clock (time_boot_ms, so it is right at any simulation speed-up),
switch to OFFBOARD, fly N laps, hold, land.  At the end it prints the tracking error it saw
(LOCAL_POSITION_NED against the circle at the same vehicle time): RMS and max, per lap.

The circle is the paper's, x = cx + r cos(w t), y = cy + r sin(w t) with x east and y north,
centred so that it starts where the vehicle hovers after take-off (east of the centre).

MAVLink only (pymavlink), so it flies PX4 SITL too:
    python mission/circle.py --url udpin:127.0.0.1:14540 --laps 2

Exit codes: 0 flown and landed; 1 failed (the reason on stderr); 2 bad arguments;
3 flown, but the last lap's RMS error exceeded --max-rms-m.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as m  # noqa: E402
from _vehicle import Setpoint, connect  # noqa: E402
from tiltrotor_sitl.argtypes import positive_float  # noqa: E402


def circle_setpoint(centre_ne: tuple[float, float], radius_m: float, omega_rad_s: float,
                    altitude_m: float, tau_s: float) -> Setpoint:
    """The circle at tau_s seconds after its start, in NED (east = cx + r cos, north = cy + r sin)."""
    c, s = math.cos(omega_rad_s * tau_s), math.sin(omega_rad_s * tau_s)
    return Setpoint(x=centre_ne[0] + radius_m * s, y=centre_ne[1] + radius_m * c, z=-altitude_m,
                    vx=radius_m * omega_rad_s * c, vy=-radius_m * omega_rad_s * s, vz=0.0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    m.add_common_arguments(p)
    m.add_stream_argument(p)
    p.add_argument("--radius", type=positive_float, default=5.0, metavar="M", help="circle radius (default 5 m)")
    p.add_argument("--omega", type=float, default=0.1, metavar="RAD_S",
                   help="angular rate, negative for clockwise (default 0.1 rad/s)")
    p.add_argument("--altitude", type=positive_float, default=3.0, metavar="M", help="above home (default 3 m)")
    p.add_argument("--laps", type=int, default=2, help="number of laps (default 2)")
    p.add_argument("--max-rms-m", type=positive_float, default=None, metavar="M",
                   help="exit 3 if the last lap's RMS error is above this")
    p.add_argument("--no-land", action="store_true", help="hold at the end instead of landing")
    args = p.parse_args(argv)
    if args.laps < 1 or not math.isfinite(args.omega) or args.omega == 0.0:
        p.error("--laps must be >= 1 and --omega a non-zero number")
    return m.run_mission(lambda: fly(args))


def fly(args: argparse.Namespace) -> int:
    with connect(args.url, wall_s=args.connect_timeout) as v:
        m.lift_off(v, args.altitude, keep_streams=args.keep_streams)

        # the circle starts where we hover: the centre is one radius west of us
        start = v.position
        centre_ne = (start.x, start.y - args.radius)
        lap_s = 2.0 * math.pi / abs(args.omega)
        total_s = args.laps * lap_s
        t0_ms: list[int] = []  # vehicle time at which the circle starts (set once OFFBOARD is on)

        def setpoint(now_ms: int) -> Setpoint:
            tau = 0.0 if not t0_ms else (now_ms - t0_ms[0]) / 1000.0
            sp = circle_setpoint(centre_ne, args.radius, args.omega, args.altitude, min(tau, total_s))
            if not t0_ms or tau >= total_s:  # before and after the circle: hold still
                sp.vx = sp.vy = 0.0
            return sp

        # PX4 accepts OFFBOARD only once setpoints are streaming: stream the start point first
        m.say(f"streaming setpoints at 20 Hz (vehicle clock), circle r = {args.radius:g} m, "
              f"w = {args.omega:g} rad/s, lap {lap_s:.2f} s, {args.laps} lap(s)")
        v.setpoint_source = setpoint
        v.fly_for(1.0)
        m.set_mode(v, "OFFBOARD")
        t0_ms.append(v.now_ms)

        # fly, and compare every position report with the circle at the same vehicle time
        errors: list[list[float]] = [[] for _ in range(args.laps)]

        def on_message(msg) -> None:
            if msg.get_type() != "LOCAL_POSITION_NED" or msg.time_boot_ms < t0_ms[0]:
                return
            tau = (msg.time_boot_ms - t0_ms[0]) / 1000.0
            lap = int(tau // lap_s)
            if lap < args.laps:
                ref = circle_setpoint(centre_ne, args.radius, args.omega, args.altitude, tau)
                errors[lap].append(math.dist((msg.x, msg.y, msg.z), (ref.x, ref.y, ref.z)))

        v.listeners.append(on_message)
        for lap in range(args.laps):
            v.fly_for(lap_s - (v.now_ms - t0_ms[0]) / 1000.0 + lap * lap_s)
            if v.mode != "OFFBOARD":
                raise m.MissionError(f"the vehicle left OFFBOARD during lap {lap + 1} (now {v.mode})")
            m.say(f"lap {lap + 1}/{args.laps}: RMS {m.rms(errors[lap]) * 100:.2f} cm, "
                  f"max {max(errors[lap], default=math.nan) * 100:.2f} cm ({len(errors[lap])} samples)")
        v.listeners.remove(on_message)
        v.fly_for(1.0)  # hold the end point a moment in OFFBOARD, so a log holds every full lap

        m.stop_streaming(v, land_after=not args.no_land)

        m.say("tracking error per lap (LOCAL_POSITION_NED against the circle):")
        for lap, errs in enumerate(errors, 1):
            m.say(f"  lap {lap}: RMS {m.rms(errs) * 100:.2f} cm, max {max(errs, default=math.nan) * 100:.2f} cm, "
                  f"{len(errs)} samples")
        last = m.rms(errors[-1])
        if args.max_rms_m is not None and not last <= args.max_rms_m:
            m.say(f"mission flown, but the last lap's RMS {last * 100:.2f} cm exceeds {args.max_rms_m * 100:.2f} cm")
            return m.EXIT_CHECK
        m.say("mission complete")
        return m.EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
