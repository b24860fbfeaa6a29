"""The Zenoh options of ``tiltrotor-sitl run`` and the sink they ask for (the service's only
extra :class:`~tiltrotor_sitl.service.sinks.TelemetrySink`; :mod:`.run` finds it here)."""

from __future__ import annotations

import argparse

from ..service import console as con
from ..service.sinks import TelemetrySink
from ..telemetry.zenoh_config import DEFAULT_PREFIX, check_prefix, service_config
from ..telemetry.zenoh_sink import DEFAULT_GAIT_HZ, DEFAULT_STATE_HZ, ZenohTelemetrySink
from ..argtypes import positive_float


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """The Zenoh options of ``tiltrotor-sitl run``."""
    g = parser.add_argument_group(
        "Zenoh telemetry",
        "Publishes <prefix>/<sysid>/{state,status,gait}, answers <prefix>/<sysid>/params/** and "
        "state queries, and holds the liveliness token <prefix>/<sysid>/alive. Default: peer mode "
        "listening on tcp/127.0.0.1:(7447+instance), multicast scouting off.")
    g.add_argument("--no-zenoh", action="store_true", help="do not publish over Zenoh")
    g.add_argument("--zenoh-config", metavar="FILE",
                   help="Zenoh's own JSON5 session configuration, used as given")
    g.add_argument("--zenoh-connect", metavar="ENDPOINT", action="append", default=[],
                   help="join a Zenoh router, e.g. tcp/10.0.0.2:7447 (client mode; repeatable)")
    g.add_argument("--zenoh-listen", metavar="ENDPOINT", action="append", default=[],
                   help="listen here instead of tcp/127.0.0.1:(7447+instance) (repeatable)")
    g.add_argument("--zenoh-prefix", metavar="PREFIX", default=DEFAULT_PREFIX,
                   help=f"key-expression prefix (default: {DEFAULT_PREFIX})")
    g.add_argument("--zenoh-state-hz", metavar="HZ", type=positive_float, default=DEFAULT_STATE_HZ,
                   help=f"state rate in simulation time (default: {DEFAULT_STATE_HZ:g})")
    g.add_argument("--zenoh-gait-hz", metavar="HZ", type=positive_float, default=DEFAULT_GAIT_HZ,
                   help=f"gait rate in simulation time (default: {DEFAULT_GAIT_HZ:g})")


def sink_from_args(args: argparse.Namespace, system_id: int, instance: int, *, session=None) -> TelemetrySink | None:
    """The Zenoh sink the ``run`` options ask for (None with ``--no-zenoh``); ``session``: a fleet's shared
    session (``run --count``), else the sink opens its own."""
    if getattr(args, "no_zenoh", False):
        return None
    prefix = check_prefix(getattr(args, "zenoh_prefix", DEFAULT_PREFIX))
    config = service_config(args, instance)
    sink = ZenohTelemetrySink(config, system_id, prefix=prefix,
                              state_hz=getattr(args, "zenoh_state_hz", DEFAULT_STATE_HZ),
                              gait_hz=getattr(args, "zenoh_gait_hz", DEFAULT_GAIT_HZ), session=session)
    con.out(f"zenoh: {sink.describe()}")
    return sink
