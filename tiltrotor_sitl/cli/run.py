"""``tiltrotor-sitl run``: start one simulated vehicle on MAVLink (PX4 SITL's ports).

    tiltrotor-sitl run                       # GCS link -> 127.0.0.1:14550, API link -> 127.0.0.1:14540
    tiltrotor-sitl run --instance 1          # system id 2, API port 14541 (a second vehicle)
    tiltrotor-sitl run --speedup max --mavlink tcpin:127.0.0.1:5760 --duration 60

Errors (bad URL, port in use, bad config or parameter) end with one line and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import signal
from pathlib import Path

from ..service import console as con
from ..argtypes import positive_float

from .run_vehicle import (  # noqa: F401  (re-exported: the tests and sweep read them here)
    API_PORT, GCS_PORT, _zenoh_module, api_port, apply_params, build_vehicle, check_instance, check_run_options,
    default_out, link_specs, load_settings, parse_home, report_vehicle)


# ---------------------------------------------------------------- arguments
def _speedup(text: str):
    if text.lower() == "max":
        return None
    try:
        return positive_float(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be a number > 0 or 'max', got {text!r}") from None


def _rate_B_s(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be bytes per second > 0, got {text!r}") from None
    if not (math.isfinite(v) and 100 <= v <= 1e9):
        raise argparse.ArgumentTypeError(f"must be 100..1e9 bytes per second, got {text!r}")
    return v


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="start the simulated vehicle on MAVLink (PX4 SITL ports)",
        description="Start one simulated tilt-rotor, landed and disarmed at home, on MAVLink as PX4 SITL does: "
                    "GCS link to 127.0.0.1:14550, API link to 127.0.0.1:14540+N, answering any peer that sends a valid "
                    "(with a key: signed) frame.")
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="vehicle instance: system id N+1, API port 14540+N (default 0)")
    p.add_argument("--speedup", type=_speedup, default=1.0, metavar="X",
                   help="simulation speed against wall time: a number > 0, or 'max' (default 1)")
    p.add_argument("--mavlink", action="append", default=[], metavar="[PROFILE@]URL",
                   help="an extra link: udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT, optionally "
                        "prefixed with a stream profile gcs@ (default), api@ or minimal@; repeatable")
    p.add_argument("--mavlink-rate", type=_rate_B_s, default=None, metavar="B/S",
                   help="bandwidth budget of each link, bytes per simulated second (PX4's mavlink -r): stream "
                        "rate requests beyond it are clamped (default 80000)")
    p.add_argument("--no-default-links", action="store_true",
                   help="do not open the PX4 default links (GCS 14550, API 14540+N)")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow links to bind or send to non-loopback addresses (start-up warns when signing is off)")
    p.add_argument("--signing-key-file", default=None, metavar="FILE",
                   help="MAVLink 2 signing key: 32 raw bytes, 64 hex digits or base64 (or set $TILTROTOR_SIGNING_KEY); "
                        "then only signed messages are accepted, except HEARTBEAT and RADIO_STATUS")
    p.add_argument("--allow-setup-signing", action="store_true",
                   help="with no key set, accept a key from SETUP_SIGNING (PX4 does; it lets the first sender "
                        "take the vehicle over, so it is off by default)")
    p.add_argument("--home", default=None, metavar="LAT,LON,ALT",
                   help="home latitude, longitude (deg) and altitude AMSL (m) (default PX4's 47.397742,8.545594,488)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="TOML with [vehicle] [plant] [limits] [controller] [simulation] [flight] tables and gait")
    p.add_argument("--preset", default=None, metavar="NAME",
                   help="a shipped configuration under --config (tiltrotor-sitl simulate --list-presets)")
    p.add_argument("--gait", default=None, help="gait name (overrides the config file)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a MAVLink parameter at start (validated like PARAM_SET); repeatable")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="run folder for flight.tlog and state.csv (default runs/run-<time>-i<N>); a folder "
                        "holding an earlier run is refused unless --overwrite")
    p.add_argument("--overwrite", action="store_true",
                   help="let --out replace the flight.tlog and state.csv of an earlier run in that folder")
    p.add_argument("--state-rate", type=float, default=50.0, metavar="HZ",
                   help="state-table rows per simulated second (0: no state table; default 50)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after this many simulated seconds (default: run until Ctrl-C)")
    p.add_argument("--max-log-mb", type=float, default=None, metavar="MB",
                   help="cap on the run folder (flight.tlog + state.csv together); at the cap both stop, "
                        "the vehicle flies on (default 1024)")
    mod = _zenoh_module()
    if mod is not None:
        mod.add_zenoh_arguments(p)
    from .fleet import add_fleet_arguments
    add_fleet_arguments(p)
    g = p.add_argument_group("Foxglove live view (in-process; tiltrotor-sitl view does the same over Zenoh)")
    g.add_argument("--foxglove", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                   help="serve the 3-D view as a Foxglove WebSocket on 127.0.0.1:(PORT+instance) (default PORT 8765; "
                        "every interface with --allow-remote)")
    g.add_argument("--foxglove-rate-hz", type=positive_float, default=25.0, metavar="HZ",
                   help="scene updates per simulated second (default 25)")
    p.set_defaults(func=run_command)


# ---------------------------------------------------------------- the command
def run_command(args) -> int:
    """Start the console (lines that never block the loop) and stop on any of the service's
    stop signals from here on: one that arrives during start-up stops the run as soon as
    the loop starts, with the run folder closed and the stop line printed."""
    from ..service.loop import STOP_SIGNALS

    early: list[int] = []
    old = {}
    for sig in STOP_SIGNALS:
        try:
            old[sig] = signal.signal(sig, lambda signum, _frame: early.append(signum))
        except ValueError:  # not the main thread (tests run the command in a thread)
            pass
    console = con.Console()
    try:
        return _run(args, console, early)
    finally:
        console.close()
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _run(args, console: con.Console, early: list[int]) -> int:
    if getattr(args, "count", None) is not None or getattr(args, "spacing", None) is not None:
        from .fleet import run_fleet  # several vehicles (README "Fleets")
        return run_fleet(args, console, early, run_one=run_command)
    check_instance(args.instance)
    home = parse_home(args.home)
    check_run_options(args)
    out = Path(args.out) if args.out else default_out(args.instance)
    built = build_vehicle(args, args.instance, home, out)
    built.service.stop_requested = bool(early)  # a stop signal during start-up
    built.service.run()
    report_vehicle(built, console)
    return 0
