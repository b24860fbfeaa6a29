#!/usr/bin/env python3
"""Fly the paper's circle with a fleet: N vehicles on ONE circle, vehicle k at the phase 2πk/N.

The story, for every vehicle at once (one thread each, each on its own MAVLink link): connect,
wait for health, arm, take off, stream setpoints on the vehicle's own clock, switch to OFFBOARD
and move to its start point on the common circle; once every vehicle holds its start point the
circle starts for all of them (within one pump, ~20 ms of wall time), laps are flown, each
holds, lands.  At the end it prints each vehicle's tracking error (RMS and max per lap,
LOCAL_POSITION_NED against the circle at the same vehicle time), as circle.py does for one.

The common frame: the homes (HOME_POSITION) of a fleet differ (``tiltrotor-sitl run --count N
--spacing M`` puts them on a grid); the circle's centre is their centroid, and each vehicle flies
it in its own local frame (origin at its own home), offset by its home from the first vehicle's.
The offsets are local east/north on a sphere of radius 6378137 m (equirectangular: well under a
millimetre over a fleet's hundred metres).  Vehicles fly at the same altitude; neighbours on the
circle are 2·r·sin(π/N) apart, refused below MIN_SEPARATION_M (no collision avoidance here).

Links: vehicle k on ``udpin:HOST:(FIRST_PORT + k)``, PX4 SITL's API ports 14540..14549 of
instances 0..9 (PX4 sends every later instance to 14549, so a fleet flown this way is at most 10).

    tiltrotor-sitl run --count 3 --spacing 5 &
    python mission/fleet_circle.py --count 3 --laps 1

Exit codes: 0 flown and landed; 1 failed (the reason on stderr); 2 bad arguments;
3 flown, but some vehicle's last-lap RMS error exceeded --max-rms-m.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as m  # noqa: E402
from _vehicle import connect  # noqa: E402
from circle import fly_laps, parse_circle_arguments  # noqa: E402  (the one circle flight and its options)
from tiltrotor_sitl.argtypes import int_in_range  # noqa: E402

#: PX4's own API ports are 14540+i for instances 0..9 (px4-rc.mavlink)
MAX_COUNT = 10
#: the closest two neighbours on the circle may be (m)
MIN_SEPARATION_M = 2.0
EARTH_RADIUS_M = 6378137.0
#: how long the vehicles wait for one another at the start point (vehicle seconds)
START_WAIT_S = 120.0


def home_offset_ne_m(home, ref) -> tuple[float, float]:
    """North, east (m) of ``home`` from ``ref`` (lat, lon in degrees): equirectangular (module doc)."""
    lat0 = math.radians(ref[0])
    return (math.radians(home[0] - ref[0]) * EARTH_RADIUS_M,
            math.radians(home[1] - ref[1]) * EARTH_RADIUS_M * math.cos(lat0))


class Formation:
    """What the vehicle threads share: their homes, the start line, and the results."""

    def __init__(self, count: int):
        self.count = count
        self.lock = threading.Lock()
        self.homes: dict[int, tuple[float, float, float]] = {}
        self.ready: set[int] = set()
        self.results: dict[int, list[list[float]]] = {}
        self.failures: dict[int, str] = {}
        self.all_homes = threading.Event()
        self.go = threading.Event()
        self.abort = threading.Event()

    def add_home(self, k: int, home) -> None:
        with self.lock:
            self.homes[k] = home
            if len(self.homes) == self.count:
                self.all_homes.set()

    def arrive(self, k: int) -> None:
        with self.lock:
            self.ready.add(k)
            if len(self.ready) == self.count:
                self.go.set()

    def fail(self, k: int, why: str) -> None:
        with self.lock:
            self.failures[k] = why
        self.abort.set()


def _wait_pumping(v, event: threading.Event, abort: threading.Event, what: str) -> None:
    """Keep ``v``'s link and setpoints going (vehicle time) until ``event``; refuse on abort or timeout."""
    v.wait_for(lambda: event.is_set() or abort.is_set(), what, vehicle_s=START_WAIT_S)
    if abort.is_set() and not event.is_set():
        raise m.MissionError(f"another vehicle failed while waiting for {what}")


def fly_one(k: int, args, f: Formation) -> None:
    label = f"[vehicle {k + 1}/{args.count}] "
    try:
        with connect(f"udpin:{args.host}:{args.first_port + k}", wall_s=args.connect_timeout) as v:
            label = f"[sysid {v.system}] "
            m.lift_off(v, args.altitude, keep_streams=args.keep_streams)
            f.add_home(k, v.home)
            _wait_pumping(v, f.all_homes, f.abort, "every vehicle's home")
            ref = f.homes[0]
            offsets = [home_offset_ne_m(f.homes[j], ref) for j in range(args.count)]
            centroid = (sum(o[0] for o in offsets) / args.count, sum(o[1] for o in offsets) / args.count)
            mine = offsets[k]
            centre_local = (centroid[0] - mine[0], centroid[1] - mine[1])

            def start_together() -> None:
                f.arrive(k)
                _wait_pumping(v, f.go, f.abort, "every vehicle at its start point")

            f.results[k] = fly_laps(v, args.radius, args.omega, args.altitude, args.laps,
                                    phase_rad=2.0 * math.pi * k / args.count, centre_ne=centre_local,
                                    before_start=start_together, label=label)
            m.stop_streaming(v, land_after=not args.no_land)
    except m.MissionError as exc:
        f.fail(k, f"{label}{exc}")
    except Exception as exc:  # a thread's end must not pass silently
        f.fail(k, f"{label}{type(exc).__name__}: {exc}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--count", type=int_in_range(1, MAX_COUNT, "the number of vehicles"), default=3, metavar="N",
                   help=f"vehicles, 1..{MAX_COUNT} (default 3)")
    p.add_argument("--host", default="127.0.0.1", help="where the API links arrive (default 127.0.0.1)")
    p.add_argument("--first-port", type=int_in_range(1, 65535 - MAX_COUNT, "a UDP port"), default=14540,
                   metavar="PORT", help="vehicle k listens on PORT+k (default 14540, PX4's API port of instance 0)")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="wall seconds to wait for each vehicle's first HEARTBEAT (default 10)")
    m.add_stream_argument(p)
    args = parse_circle_arguments(p, argv, laps=1, rms_of="any vehicle's last-lap RMS error")
    if args.count > 1 and 2.0 * args.radius * math.sin(math.pi / args.count) < MIN_SEPARATION_M:
        p.error(f"--radius {args.radius:g}: {args.count} vehicles on it would be closer than "
                f"{MIN_SEPARATION_M:g} m; give a larger radius")
    return m.run_mission(lambda: fly(args))


def fly(args: argparse.Namespace) -> int:
    f = Formation(args.count)
    threads = [threading.Thread(target=fly_one, args=(k, args, f), daemon=True) for k in range(args.count)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if f.failures:
        raise m.MissionError("; ".join(f.failures[k] for k in sorted(f.failures)))
    m.say("tracking error per vehicle and lap (LOCAL_POSITION_NED against the common circle):")
    last_rms = []
    for k in sorted(f.results):
        for lap, errs in enumerate(f.results[k], 1):
            m.say(f"  vehicle {k + 1} (phase {360.0 * k / args.count:g} deg) lap {lap}: RMS {m.rms(errs) * 100:.2f} cm, "
                  f"max {max(errs, default=math.nan) * 100:.2f} cm, {len(errs)} samples")
        last_rms.append(m.rms(f.results[k][-1]))
    over = [x for x in last_rms if args.max_rms_m is not None and not x <= args.max_rms_m]
    if over:
        m.say(f"mission flown, but a last-lap RMS of {over[0] * 100:.2f} cm exceeds {args.max_rms_m * 100:.2f} cm")
        return m.EXIT_CHECK
    m.say("fleet mission complete")
    return m.EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
