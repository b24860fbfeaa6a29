"""A scripted flight through the real service loop, with no client: takeoff, a reposition, an
orbit, RTL and the landing's auto-disarm, on a GCS and an API link (PX4's default streams), the
tlog and the state table at 50 Hz, at --speedup max.  Nothing in it reads the wall clock's
value (the SYS_STATUS load figure is frozen), so every run sends the same frames.

    python tests/support/loop_flight.py SECONDS   (with PYTHONPATH at the tree to run)

prints ``iterations N hash H``: H covers every frame (instant, link, bytes), the tlog and the
state table.  tests/benchmarks/test_bench_loop_instructions.py runs it under callgrind."""

from __future__ import annotations

import hashlib
import socket
import sys
import tempfile
from pathlib import Path


def main(seconds: float) -> None:
    from tiltrotor_sitl.cli.run import load_settings
    from tiltrotor_sitl.core.geodesy import Home
    from tiltrotor_sitl.mavlink.endpoint import MavlinkEndpoint
    from tiltrotor_sitl.mavlink.links import LinkSpec
    from tiltrotor_sitl.mavlink.transports import open_link
    from tiltrotor_sitl.service import loop
    from tiltrotor_sitl.service.pacing import Pacer
    from tiltrotor_sitl.service.vehicle import Vehicle
    from tiltrotor_sitl.telemetry.recorder import RunRecorder

    loop.FLUSH_EVERY_S = 1e9  # the load figure (SYS_STATUS) follows the wall clock; files are written at close
    sinks = []
    for _ in range(2):  # nobody reads them: the frames are dropped at the receiver
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        sinks.append(s)
    links = [open_link(LinkSpec("udpout", "127.0.0.1", s.getsockname()[1], p)) for s, p in zip(sinks, ("gcs", "api"))]
    v = Vehicle(load_settings(None, None), Home(), 1)
    out = Path(tempfile.mkdtemp(prefix="loop-flight-"))
    rec = RunRecorder(out, 0, 20_000)
    h = hashlib.sha256()

    def record(t, frames, link=None):
        h.update(repr((t, None if link is None else link.link.profile)).encode())
        for f in frames:
            h.update(f)
        rec.tlog.write(t, frames, link)

    ep = MavlinkEndpoint(v, links, 0, 0, record=record)
    rec.tlog.thin_ids = ep.telemetry.streamable
    ep.coalesce_bytes = 1000  # as run --speedup max
    svc = loop.Service(v, ep, Pacer(None), recorder=rec, duration_us=int(seconds * 1e6))
    fl = v.flight
    fl.arm(0, v.snapshot)
    fl.takeoff(0, v.snapshot, 3.0)
    v.events.extend(fl.drain()[0])
    script = {8_000_000: lambda t, s: fl.reposition(t, s, (20.0, 10.0, 5.0), None, None),
              25_000_000: lambda t, s: fl.orbit(t, s, 5.0, 2.0, 0, (20.0, 15.0), float("nan")),
              40_000_000: lambda t, s: fl.rtl(t, s)}
    advance = svc._advance_to

    def scripted(target):
        for at in sorted(script):
            if v.sim.t_us >= at:
                script.pop(at)(v.sim.t_us, v.snapshot)
                svc._drain_flight()
        advance(target)
    svc._advance_to = scripted
    svc.run()
    for name in ("state.csv", "flight.tlog"):
        h.update((out / name).read_bytes())
    print(f"iterations {svc.iterations} hash {h.hexdigest()[:16]}")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 60.0)
