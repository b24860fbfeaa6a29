"""Stream-rate requests within the link's bandwidth budget (README "Resource bounds"; the budget's rules are
in :mod:`.streams`): SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM for
:class:`~.endpoint.MavlinkEndpoint`, which this mixin is part of.

Decision (PX4 answers every SET_MESSAGE_INTERVAL ACCEPTED and silently scales all streams
to its ``-r`` rate): a request beyond the budget is ACCEPTED at the fastest rate that fits,
with a STATUSTEXT WARNING naming the granted rate and the budget (GET_MESSAGE_INTERVAL
reports it too); when not even one message per 10 s fits it is DENIED with the reason.
REQUEST_DATA_STREAM has no ACK: its clamps go out in one STATUSTEXT per request.

How long a client's rate change lasts (decided here): PX4 keeps a
SET_MESSAGE_INTERVAL change for the life of the mavlink instance, and so does this vehicle (a
pymavlink script may set a rate and then only listen).  REQUEST_DATA_STREAM is ArduPilot's group
request (deprecated in MAVLink for SET_MESSAGE_INTERVAL): dronekit and MAVProxy send it (every
group at 4 Hz), and it otherwise left the next client on the link -- QGC, which never asks a PX4
for rates, or MAVSDK -- with 4 Hz streams.  So the streams a REQUEST_DATA_STREAM set return to
the profile's defaults once no valid frame has arrived on the link for ``links.PEER_EXPIRY_S``
(10 s, PX4's COM_DL_LOSS_T, the clock that expires a UDP peer), with a console line.  dronekit
and MAVProxy send HEARTBEAT at 1 Hz, so their rates last as long as they run.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mav

from ..flight.severity import Severity
from ..flight.logic import ACCEPTED, DENIED, CommandResult
from .codec import P
from .links import PEER_EXPIRY_S
from .streams import DATA_STREAM_GROUPS, interval_us

if TYPE_CHECKING:
    from .endpoint import LinkState


class StreamRequests:
    """Uses the endpoint's ``telemetry``, ``links``, ``vehicle`` and ``t_us``."""

    def _frame_bytes(self, mid: int) -> int:
        """What one emission of a stream costs on the wire, counted at the full signed frame
        size (12 header + payload + 13 signature) so a key does not change the budget."""
        n = len(self.telemetry.payloads(mid)) if self.telemetry.snap is not None else 1
        return max(1, n) * (25 + P[mid].cls.unpacker.size)

    def _check_budgets(self) -> None:
        """A profile that does not fit its link's budget is slowed as a whole (PX4's rate_mult)."""
        self._budget_checked = True
        for ls in self.links:
            factor = ls.schedule.scale_to(ls.budget_B_s, self._frame_bytes)
            if factor > 1.0:
                self.vehicle.say(Severity.WARNING, f"MAVLink {ls.link.spec.text or ls.link.spec.scheme}: the {ls.link.profile} "
                                    f"streams need {factor:.2f}x the link budget of {ls.budget_B_s:g} B/s: every "
                                    f"stream slowed by that factor (--mavlink-rate)")

    def _expire_client_rates(self) -> None:
        """A link whose clients have all been silent for PEER_EXPIRY_S gets its profile's defaults
        back for the streams a REQUEST_DATA_STREAM set (see the module doc)."""
        now = None
        for ls in self.links:
            if not ls.schedule.group_set:
                continue
            now = time.monotonic() if now is None else now
            if now - ls.heard_wall_s <= PEER_EXPIRY_S:
                continue
            n = len(ls.schedule.group_set)
            ls.schedule.restore_group_rates(self.t_us)
            ls.schedule.scale_to(ls.budget_B_s, self._frame_bytes)
            self.vehicle.console(f"MAVLink {ls.link.spec.text or ls.link.spec.scheme}: no client for "
                                 f"{PEER_EXPIRY_S:g} s: the {n} streams REQUEST_DATA_STREAM set are back to their "
                                 f"{ls.link.profile} defaults")

    def _grant(self, ls: LinkState, mid: int, interval: int) -> tuple[int | None, str]:
        """Fit a requested interval (µs > 0) into the budget: (granted interval or None, why)."""
        granted = ls.schedule.fit_interval(mid, interval, ls.budget_B_s, self._frame_bytes)
        name = mav.mavlink_map[mid].msgname
        used = ls.schedule.bandwidth_B_s(self._frame_bytes, exclude=mid)
        budget = f"link budget {ls.budget_B_s:g} B/s, {used:.0f} B/s used by the other streams"
        if granted is None:
            return None, f"{name} at {1e6 / interval:g} Hz refused: no bandwidth left ({budget})"
        if granted > interval:
            return granted, f"{name} limited to {1e6 / granted:.3g} Hz instead of {1e6 / interval:g} Hz ({budget})"
        return granted, ""

    def _set_interval(self, ls: LinkState, msg_id: float, interval: float) -> CommandResult:
        mid = int(msg_id) if math.isfinite(msg_id) else -1
        if mid not in self.telemetry.streamable:
            return CommandResult(DENIED, f"SET_MESSAGE_INTERVAL: message {mid} cannot be streamed", 4)
        if not math.isfinite(interval) or (interval < 0 and interval != -1):
            return CommandResult(DENIED, f"SET_MESSAGE_INTERVAL: interval {interval} is not valid "
                                         f"(µs > 0, -1 stops, 0 restores the default)", 4)
        iv = int(interval)
        if iv == 0:
            iv = ls.schedule.defaults.get(mid, -1)
        ls.schedule.group_set.discard(mid)  # SET_MESSAGE_INTERVAL's rate lasts (PX4)
        if iv < 0:
            ls.schedule.set_interval(mid, -1, self.t_us)
            return CommandResult(ACCEPTED)
        granted, why = self._grant(ls, mid, iv)
        if granted is None:  # PX4 accepts and scales; with nothing left a refusal is the honest answer
            return CommandResult(DENIED, f"SET_MESSAGE_INTERVAL: {why}", 4)
        ls.schedule.set_interval(mid, granted, self.t_us)
        # clamped: ACCEPTED as PX4 answers, the granted rate in a STATUSTEXT (and GET_MESSAGE_INTERVAL)
        return CommandResult(ACCEPTED, f"SET_MESSAGE_INTERVAL: {why}" if why else "", 4)

    def _request_data_stream(self, ls: LinkState, msg) -> None:
        group = DATA_STREAM_GROUPS.get(msg.req_stream_id)
        if group is None:
            return
        rate = msg.req_message_rate if msg.start_stop else 0
        clamped = []
        for mid in group:
            if mid not in self.telemetry.streamable:
                continue
            ls.schedule.group_set.add(mid)
            if rate <= 0:
                ls.schedule.set_rate(mid, 0, self.t_us)
                continue
            granted, why = self._grant(ls, mid, interval_us(rate))
            if granted is not None:
                ls.schedule.set_interval(mid, granted, self.t_us)
            if why:
                clamped.append(why)
        if clamped:  # REQUEST_DATA_STREAM has no ACK: the operator hears it once per request
            self.vehicle.say(Severity.WARNING, f"REQUEST_DATA_STREAM {msg.req_stream_id}: {'; '.join(clamped)}"[:400])
