"""``tiltrotor-sitl view``: a live 3-D view of the vehicles for Foxglove.

Subscribes to the vehicles' Zenoh telemetry (connecting to tcp/127.0.0.1:7447, the first
service's peer, unless --zenoh-connect or --zenoh-config says otherwise) and serves it as a
Foxglove WebSocket on ws://127.0.0.1:8765.  Open Foxglove (desktop or the web app), choose
"Open connection", "Foxglove WebSocket", that URL, then import docs/foxglove-layout.json
(README, "Live 3-D view").

Channels: /tf (foxglove.FrameTransform), /scene (foxglove.SceneUpdate: airframe, rotor
discs tilted by alpha_i, thrust arrows, reference point and path, trail, ground grid),
/vehicle/SYSID/state (JSON, the logger's columns), /status (foxglove.Log).  The same
channels are in an MCAP log (log --out X.mcap).  Stop with Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal

from ..errors import CliError
from ..telemetry.live_view import DEFAULT_PORT, DEFAULT_RATE_HZ, LiveView
from ..telemetry.log_sources import DEFAULT_CONNECT
from ..telemetry.zenoh_config import DEFAULT_PREFIX, build_config, check_prefix, open_session
from ..argtypes import plain_text, port, positive_float, sysid_or_all


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="live 3-D view of the vehicles: a Foxglove WebSocket fed by Zenoh",
                       description=plain_text(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--zenoh-connect", metavar="ENDPOINT", action="append", default=[],
                   help=f"Zenoh endpoint of a service or router (default {DEFAULT_CONNECT}; repeatable)")
    p.add_argument("--zenoh-config", metavar="FILE", help="Zenoh's own JSON5 session configuration")
    p.add_argument("--prefix", default=DEFAULT_PREFIX, help=f"Zenoh key prefix (default: {DEFAULT_PREFIX})")
    p.add_argument("--sysid", type=sysid_or_all, default="*", help="system id to show, or '*' for all (default: '*')")
    p.add_argument("--port", type=port, default=DEFAULT_PORT, help=f"WebSocket port (default {DEFAULT_PORT}; 0: any free)")
    p.add_argument("--allow-remote", action="store_true",
                   help="listen on every interface instead of 127.0.0.1 (no authentication: trusted networks only)")
    p.add_argument("--rate-hz", type=positive_float, default=DEFAULT_RATE_HZ, metavar="HZ",
                   help=f"scene updates per vehicle per simulated second (default {DEFAULT_RATE_HZ:g})")
    p.set_defaults(func=view_main)


def view_main(args: argparse.Namespace) -> int:
    prefix = check_prefix(args.prefix)
    if args.zenoh_config:
        config = build_config(config_file=args.zenoh_config, connect=args.zenoh_connect)
    else:
        config = build_config(mode="client", connect=args.zenoh_connect or [DEFAULT_CONNECT])
    session = open_session(config, "view")
    stop: list[int] = []
    old = {s: signal.signal(s, lambda n, _f: stop.append(n)) for s in (signal.SIGINT, signal.SIGTERM)}
    view = None
    try:
        try:
            view = LiveView(session, prefix=prefix, sysid=args.sysid, host="0.0.0.0" if args.allow_remote else "127.0.0.1",
                            port=args.port, rate_hz=args.rate_hz)
        except Exception as exc:  # the SDK's error for a port in use
            raise CliError(f"view: cannot serve on port {args.port}: {exc}") from None
        print(f"view: ws://{'0.0.0.0' if args.allow_remote else '127.0.0.1'}:{view.port} "
              f"(Foxglove WebSocket), vehicles {prefix}/{args.sysid}", flush=True)
        view.run(lambda: bool(stop))
        print(f"view: stopped; {view.received} samples received, {view.sent} sent, {view.bad} bad", flush=True)
    finally:
        if view is not None:
            view.close()
        for s, h in old.items():
            signal.signal(s, h)
        try:
            session.close()
        except Exception:
            pass
    return 0
