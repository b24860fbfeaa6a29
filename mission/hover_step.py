#!/usr/bin/env python3
"""Step response in x (north), y (east) and z (up), for tuning: rise time and overshoot.

The story: connect, wait for health, arm, take off, hold in OFFBOARD (position setpoints at
20 Hz of the vehicle's clock), then step the position setpoint by --step-m along each axis in
turn, recording LOCAL_POSITION_NED for --settle-s seconds after each step, and report:

* rise time: from 10 % to 90 % of the step (seconds of vehicle time);
* overshoot: the largest excursion past the target, in % of the step;
* settling time: after which the response stays within 5 % of the step.

Then hold and land.  MAVLink only (pymavlink), so it runs against PX4 SITL too:
    python mission/hover_step.py --step-m 1 --axes x,y,z

Exit codes: 0 flown and landed, every step measured; 1 failed (the reason on stderr);
2 bad arguments.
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

AXES = {"x": (0, 1.0, "north"), "y": (1, 1.0, "east"), "z": (2, -1.0, "up")}  # NED index, sign


def step_metrics(t_s: list[float], y: list[float], y0: float, step: float) -> dict[str, float]:
    """Rise time 10-90 %, overshoot %, 5 % settling time of a response y(t) to a step y0 -> y0 + step."""
    if not t_s:
        return {"rise_s": math.nan, "overshoot_pct": math.nan, "settle_s": math.nan, "final_error_pct": math.nan}
    frac = [(yi - y0) / step for yi in y]
    t10 = next((t for t, f in zip(t_s, frac) if f >= 0.1), math.nan)
    t90 = next((t for t, f in zip(t_s, frac) if f >= 0.9), math.nan)
    overshoot = max(0.0, max(frac) - 1.0) * 100.0
    settle = 0.0
    for t, f in zip(t_s, frac):
        if abs(f - 1.0) > 0.05:
            settle = t
    return {"rise_s": t90 - t10, "overshoot_pct": overshoot,
            "settle_s": settle if settle < t_s[-1] else math.nan,
            "final_error_pct": abs(frac[-1] - 1.0) * 100.0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    m.add_common_arguments(p)
    m.add_stream_argument(p)
    p.add_argument("--altitude", type=positive_float, default=3.0, metavar="M", help="hover height (default 3 m)")
    p.add_argument("--step-m", type=positive_float, default=1.0, metavar="M", help="step size (default 1 m)")
    p.add_argument("--settle-s", type=positive_float, default=10.0, metavar="S",
                   help="vehicle seconds recorded after each step (default 10)")
    p.add_argument("--axes", default="x,y,z", help="axes to step, in order (default x,y,z)")
    args = p.parse_args(argv)
    axes = [a.strip() for a in args.axes.split(",") if a.strip()]
    if not axes or any(a not in AXES for a in axes):
        p.error(f"--axes: a comma-separated list of x, y, z, got {args.axes!r}")
    return m.run_mission(lambda: fly(args, axes))


def fly(args: argparse.Namespace, axes: list[str]) -> int:
    with connect(args.url, wall_s=args.connect_timeout) as v:
        m.lift_off(v, args.altitude, keep_streams=args.keep_streams)

        # hold here in OFFBOARD: stream the hover point first, as PX4 requires
        target = [v.position.x, v.position.y, -args.altitude]
        v.setpoint_source = lambda now_ms: Setpoint(*target)
        v.fly_for(1.0)
        m.set_mode(v, "OFFBOARD")
        v.fly_for(3.0)  # let the take-off settle before the first step

        results = {}
        for axis in axes:
            i, sign, name = AXES[axis]
            pos = v.position
            y0 = (pos.x, pos.y, pos.z)[i] * sign
            target[i] += sign * args.step_m
            t_step = v.now_ms
            t_s: list[float] = []
            y: list[float] = []

            def record(msg, i=i, sign=sign) -> None:
                if msg.get_type() == "LOCAL_POSITION_NED" and msg.time_boot_ms >= t_step:
                    t_s.append((msg.time_boot_ms - t_step) / 1000.0)
                    y.append((msg.x, msg.y, msg.z)[i] * sign)

            m.say(f"step {axis} ({name}) by {args.step_m:g} m ...")
            v.listeners.append(record)
            v.fly_for(args.settle_s)
            v.listeners.remove(record)
            if v.mode != "OFFBOARD":
                raise m.MissionError(f"the vehicle left OFFBOARD during the {axis} step (now {v.mode})")
            r = step_metrics(t_s, y, y0, args.step_m)
            results[axis] = r
            m.say(f"step {axis}: rise {r['rise_s']:.2f} s (10-90 %), overshoot {r['overshoot_pct']:.1f} %, "
                  f"settling {r['settle_s']:.2f} s (5 %), final error {r['final_error_pct']:.1f} % "
                  f"({len(t_s)} samples)")

        m.stop_streaming(v)
        m.say("step responses:")
        for axis, r in results.items():
            m.say(f"  {axis}: rise {r['rise_s']:.2f} s, overshoot {r['overshoot_pct']:.1f} %, "
                  f"settling {r['settle_s']:.2f} s")
        if any(math.isnan(r["rise_s"]) for r in results.values()):
            bad = [a for a, r in results.items() if math.isnan(r["rise_s"])]
            raise m.MissionError(f"no complete rise (10-90 %) within {args.settle_s:g} s on axis {', '.join(bad)}")
        m.say("mission complete")
        return m.EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
