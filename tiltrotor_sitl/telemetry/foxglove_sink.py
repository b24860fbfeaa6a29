"""``run --foxglove [PORT]``: the live view served by the service itself, no Zenoh in between.

A :class:`~tiltrotor_sitl.service.sinks.TelemetrySink`: after each loop iteration, when the
vehicle's ``t_us`` reaches the next due time (``live_view.Thinner``, ``--foxglove-rate-hz``
in simulation time), the snapshot becomes the same state row a Zenoh subscriber would get
(``schema.state_sample``) and goes out on the view's channels (``foxglove_channels``) through
the Foxglove SDK's WebSocket server; status changes and STATUSTEXT go to ``/status``.
Nothing here can raise into the service loop: a failure is counted and reported once.
"""

from __future__ import annotations

import math
from typing import Any

from .foxglove_channels import VehicleChannels
from .live_view import CLIENT_BACKLOG, Thinner
from .schema import state_sample


def _finite(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


class FoxgloveSink:
    def __init__(self, system_id: int, *, host: str, port: int, rate_hz: float):
        import foxglove
        self.system_id = system_id
        self.context = foxglove.Context()
        self.channels = VehicleChannels(self.context)
        self.server = foxglove.start_server(name=f"tiltrotor-sitl {system_id}", host=host, port=port,
                                            context=self.context, message_backlog_size=CLIENT_BACKLOG)
        self.thinner = Thinner(rate_hz)
        self._seq = 0
        self._last_status: tuple | None = None
        self.errors = 0
        self.last_error: str | None = None

    @property
    def port(self) -> int:
        return self.server.port

    def describe(self) -> str:
        return f"ws://{self.server.host if hasattr(self.server, 'host') else '127.0.0.1'}:{self.port} (Foxglove WebSocket)"

    def publish(self, snapshot, status) -> None:
        try:
            key = (status.mode, status.armed, status.landed_state, status.failsafe)
            if key != self._last_status:
                self._last_status = key
                self.channels.event({"event": "state_change", "t_us": int(snapshot.t_us), "sysid": self.system_id,
                                     "mode": key[0], "armed": key[1], "landed_state": key[2], "failsafe": key[3],
                                     "changed": []})
            if not self.thinner.take(self.system_id, int(snapshot.t_us)):
                return
            sample = state_sample(self._seq, snapshot, status, self.system_id)
            self._seq += 1
            self.channels.row({k: _finite(float(v)) if hasattr(v, "dtype") else _finite(v) for k, v in sample.items()})
        except Exception as exc:  # never into the service loop
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"

    def status_text(self, t_us: int, severity: int, text: str) -> None:
        try:
            self.channels.event({"event": "statustext", "t_us": int(t_us), "severity": int(severity),
                                 "text": str(text), "sysid": self.system_id})
        except Exception as exc:
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"

    def close(self) -> None:
        for closer in (self.server.stop, self.channels.close):
            try:
                closer()
            except Exception:
                pass
