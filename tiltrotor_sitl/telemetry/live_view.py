"""``tiltrotor-sitl view``: vehicles' Zenoh telemetry served as a Foxglove WebSocket.

Subscribes to ``<prefix>/<sysid>/state`` and ``.../status`` (``--sysid '*'``: every
vehicle), checks each state sample as the logger does (``log_schema.validate_state``: a bad
one is counted and skipped, never shown, never fatal), and logs what passes on the
channels of ``foxglove_channels`` (the same as an MCAP log's) to the Foxglove SDK's
WebSocket server.

Rate: each vehicle's samples are thinned to ``rate_hz`` in *vehicle time* (a sample is
sent when its ``t_us`` reaches the next due time, which then moves on by one period), so
the view sends the same picture at any ``--speedup`` and a fast simulation does not flood
the browser.  Bounds: the Zenoh queues (:data:`STATE_QUEUE`), the server's per-client
backlog (:data:`CLIENT_BACKLOG` messages, oldest dropped first), the trail
(``scene.TRAIL_POINTS``), and at most :data:`MAX_VEHICLES` vehicles.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

from .foxglove_channels import VehicleChannels
from .log_schema import decode_payload, validate_state

DEFAULT_PORT = 8765
DEFAULT_RATE_HZ = 25.0
STATE_QUEUE = 1 << 12
STATUS_QUEUE = 1 << 8
CLIENT_BACKLOG = 1024
MAX_VEHICLES = 64


@dataclass
class Thinner:
    """Per-vehicle decimation to ``rate_hz`` in vehicle time (see the module docstring)."""

    rate_hz: float
    _due_us: dict[int, int] = field(default_factory=dict)

    def take(self, sysid: int, t_us: int) -> bool:
        period = max(1, int(round(1e6 / self.rate_hz)))
        due = self._due_us.get(sysid)
        if due is None or t_us >= due + period or t_us < due - period:  # first, a gap, or a restart
            self._due_us[sysid] = t_us + period
            return True
        if t_us >= due:
            self._due_us[sysid] = due + period
            return True
        return False


class LiveView:
    """The bridge: Zenoh samples in (:meth:`poll`), Foxglove messages out."""

    def __init__(self, session, *, prefix: str, sysid: int | str, host: str, port: int, rate_hz: float):
        import foxglove
        import orjson
        import zenoh
        self._loads = orjson.loads
        self.context = foxglove.Context()
        self.channels = VehicleChannels(self.context)
        self.server = foxglove.start_server(name="tiltrotor-sitl", host=host, port=port, context=self.context,
                                            message_backlog_size=CLIENT_BACKLOG)
        self.thinner = Thinner(rate_hz)
        self.state_sub = session.declare_subscriber(f"{prefix}/{sysid}/state", zenoh.handlers.FifoChannel(STATE_QUEUE))
        self.status_sub = session.declare_subscriber(f"{prefix}/{sysid}/status",
                                                     zenoh.handlers.FifoChannel(STATUS_QUEUE))
        self.received = self.sent = self.bad = 0
        self.vehicles: set[int] = set()

    @property
    def port(self) -> int:
        return self.server.port

    def poll(self) -> int:
        """Move what Zenoh has queued to the server; returns how many samples were taken."""
        got = 0
        while (s := self.state_sub.try_recv()) is not None:
            got += 1
            self.received += 1
            sample, reason = decode_payload(s.payload.to_bytes(), self._loads)
            row = None
            if reason is None:
                row, reason = validate_state(sample)
            if row is None or (row["sysid"] not in self.vehicles and len(self.vehicles) >= MAX_VEHICLES):
                self.bad += 1
                continue
            self.vehicles.add(row["sysid"])
            if self.thinner.take(row["sysid"], row["t_us"]):
                self.channels.row(row)
                self.sent += 1
        while (s := self.status_sub.try_recv()) is not None:
            event, reason = decode_payload(s.payload.to_bytes(), self._loads)
            if reason is None and isinstance(event, dict):
                try:
                    self.channels.event(event)
                except Exception:  # an odd event: never the end of the view
                    self.bad += 1
        return got

    def run(self, stop: Callable[[], bool]) -> None:
        while not stop():
            if self.poll() == 0:
                time.sleep(0.005)

    def close(self) -> None:
        for closer in (self.state_sub.undeclare, self.status_sub.undeclare, self.server.stop, self.channels.close):
            try:
                closer()
            except Exception:
                pass
