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
    args = parse_circle_arguments(p, argv, laps=2, rms_of="the last lap's RMS error")
    return m.run_mission(lambda: fly(args))


def parse_circle_arguments(p: argparse.ArgumentParser, argv, *, laps: int, rms_of: str) -> argparse.Namespace:
    """The circle's options (circle.py, fleet_circle.py), parsed and checked."""
    p.add_argument("--radius", type=positive_float, default=5.0, metavar="M", help="circle radius (default 5 m)")
    p.add_argument("--omega", type=float, default=0.1, metavar="RAD_S",
                   help="angular rate, negative for clockwise (default 0.1 rad/s)")
    p.add_argument("--altitude", type=positive_float, default=3.0, metavar="M", help="above home (default 3 m)")
    p.add_argument("--laps", type=int, default=laps, help=f"number of laps (default {laps})")
    p.add_argument("--max-rms-m", type=positive_float, default=None, metavar="M",
                   help=f"exit 3 if {rms_of} is above this")
    p.add_argument("--no-land", action="store_true", help="hold at the end instead of landing")
    args = p.parse_args(argv)
    if args.laps < 1 or not math.isfinite(args.omega) or args.omega == 0.0:
        p.error("--laps must be >= 1 and --omega a non-zero number")
    return args


def fly(args: argparse.Namespace) -> int:
    with connect(args.url, wall_s=args.connect_timeout) as v:
        m.lift_off(v, args.altitude, keep_streams=args.keep_streams)
        errors = fly_laps(v, args.radius, args.omega, args.altitude, args.laps)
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


#: the vehicle holds its start point this close (m) before the circle starts (fleet_circle.py's transit)
START_TOLERANCE_M = 0.2


def fly_laps(v, radius_m: float, omega_rad_s: float, altitude_m: float, laps: int, *, phase_rad: float = 0.0,
             centre_ne: tuple[float, float] | None = None, before_start=None,
             label: str = "") -> list[list[float]]:
    """From a hover: the circle in OFFBOARD for ``laps`` laps from the angle ``phase_rad`` of the circle
    (0: east of the centre; fleet_circle.py gives vehicle k 2πk/N), then a moment's hold in OFFBOARD.
    ``centre_ne``: the centre in the vehicle's local frame (north, east; m); None puts the start point where
    the vehicle hovers.  The vehicle first holds the start point in OFFBOARD (START_TOLERANCE_M), then
    ``before_start()`` runs (a fleet's common start; it must keep pumping ``v``).  Returns the tracking error
    samples (m) of each lap."""
    tau0 = phase_rad / omega_rad_s  # the circle's instant at the angle phase_rad
    if centre_ne is None:
        start, at0 = v.position, circle_setpoint((0.0, 0.0), radius_m, omega_rad_s, altitude_m, tau0)
        centre_ne = (start.x - at0.x, start.y - at0.y)
    lap_s = 2.0 * math.pi / abs(omega_rad_s)
    total_s = laps * lap_s
    t0_ms: list[int] = []  # vehicle time at which the circle starts (set once OFFBOARD is on)

    def setpoint(now_ms: int) -> Setpoint:
        tau = 0.0 if not t0_ms else (now_ms - t0_ms[0]) / 1000.0
        sp = circle_setpoint(centre_ne, radius_m, omega_rad_s, altitude_m, tau0 + min(tau, total_s))
        if not t0_ms or tau >= total_s:  # before and after the circle: hold still
            sp.vx = sp.vy = 0.0
        return sp

    # PX4 accepts OFFBOARD only once setpoints are streaming: stream the start point first
    m.say(f"{label}streaming setpoints at 20 Hz (vehicle clock), circle r = {radius_m:g} m, "
          f"w = {omega_rad_s:g} rad/s, lap {lap_s:.2f} s, {laps} lap(s)")
    v.setpoint_source = setpoint
    v.fly_for(1.0)
    m.set_mode(v, "OFFBOARD")
    first = setpoint(v.now_ms)
    v.wait_for(lambda: math.dist((v.position.x, v.position.y, v.position.z), (first.x, first.y, first.z))
               < START_TOLERANCE_M, "the start point of the circle", vehicle_s=60.0)
    if before_start is not None:
        before_start()
    t0_ms.append(v.now_ms)

    # fly, and compare every position report with the circle at the same vehicle time
    errors: list[list[float]] = [[] for _ in range(laps)]

    def on_message(msg) -> None:
        if msg.get_type() != "LOCAL_POSITION_NED" or msg.time_boot_ms < t0_ms[0]:
            return
        tau = (msg.time_boot_ms - t0_ms[0]) / 1000.0
        lap = int(tau // lap_s)
        if lap < laps:
            ref = circle_setpoint(centre_ne, radius_m, omega_rad_s, altitude_m, tau0 + tau)
            errors[lap].append(math.dist((msg.x, msg.y, msg.z), (ref.x, ref.y, ref.z)))

    v.listeners.append(on_message)
    for lap in range(laps):
        v.fly_for(lap_s - (v.now_ms - t0_ms[0]) / 1000.0 + lap * lap_s)
        if v.mode != "OFFBOARD":
            raise m.MissionError(f"{label}the vehicle left OFFBOARD during lap {lap + 1} (now {v.mode})")
        m.say(f"{label}lap {lap + 1}/{laps}: RMS {m.rms(errors[lap]) * 100:.2f} cm, "
              f"max {max(errors[lap], default=math.nan) * 100:.2f} cm ({len(errors[lap])} samples)")
    v.listeners.remove(on_message)
    v.fly_for(1.0)  # hold the end point a moment in OFFBOARD, so a log holds every full lap
    return errors


if __name__ == "__main__":
    sys.exit(main())
