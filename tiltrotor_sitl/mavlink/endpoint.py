"""The vehicle's MAVLink endpoint: links + framing + streams + the protocols.

It is the service's MAVLink :class:`~tiltrotor_sitl.service.sinks.TelemetrySink`
(``publish`` sends what is due, ``status_text`` sends STATUSTEXT, ``close``), and it
turns incoming messages into calls on the service's vehicle (``vehicle.flight``,
``vehicle.set_param`` ...).  Every handler runs under the loop's exception guard, and a
message that cannot be understood is answered or counted, never raised.

Incoming messages addressed to another system (target_system not 0 and not ours) or to
another component (not 0 and not 1) are ignored, as PX4 does.

MAVLink 2 signing (:mod:`tiltrotor_sitl.mavlink.signing`; docs/mavlink.md "Signing"): with a key, every frame that
passed its CRC goes through the policy before it is logged or handled; refused frames are
counted and reported (STATUSTEXT at most every 5 s of simulation time), and everything sent
is signed, each link with its own link id.  SETUP_SIGNING is honoured while disarmed (and,
with no key set, only after ``run --allow-setup-signing``: see signing.py).  The policy is
told the wall clock before each batch of input, which bounds incoming timestamps.

Peers (README "Hardening report" class 2): a frame that passed its CRC (and, with a key, was *signed* and verified)
admits its sender to the link (``Link.admit``); nothing else is ever answered (links.py).
"""

from __future__ import annotations

import selectors
import time
from typing import Callable

from pymavlink.dialects.v20 import common as mav

from ..flight.manual import Sticks
from ..flight.types import FlightMode, Setpoint, Severity
from . import codec, px4
from .codec import P, Telemetry
from .setpoints import SetpointError, setpoint_from_global, setpoint_from_local
from .commands import CommandProtocol
from .links import MAX_DATAGRAM, FrameSplitter, Link
from .missions import MissionProtocol
from .params import ParamProtocol
from .signing import MSG_ID_SETUP_SIGNING, SigningPolicy, Verdict, redact_setup_signing
from .rates import StreamRequests
from .streams import DEFAULT_BUDGET_B_S, StreamSchedule
from .wire import Framer

#: MANUAL_CONTROL's "this axis is unused"
INT16_MAX = 32767

#: refused signing frames are reported at most this often (simulation time)
SIGNING_REPORT_US = 5_000_000


class LinkState:
    """A link with its framer, schedule, splitters and decoder."""

    def __init__(self, link: Link, system_id: int, t0_us: int, streamable: frozenset[int],
                 budget_B_s: float = DEFAULT_BUDGET_B_S):
        self.link = link
        #: the link's bandwidth budget, bytes per simulated second (streams.py)
        self.budget_B_s = budget_B_s
        self.framer = Framer(system_id)
        self.schedule = StreamSchedule(link.profile, t0_us, streamable)
        #: wall time (monotonic s) of the last valid frame from any client (rates.py resets the
        #: link's client-set rates when it is older than links.PEER_EXPIRY_S)
        self.heard_wall_s = 0.0
        self.decoder = mav.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.decoder.robust_parsing = True
        self.splitters: dict[object, FrameSplitter] = {}
        self.out: list[bytes] = []
        #: frames already logged but not yet sent (only while coalescing, see MavlinkEndpoint.flush)
        self.pending: list[bytes] = []
        self.pending_size = 0

    def splitter(self, peer) -> FrameSplitter:
        sp = self.splitters.get(peer)
        if sp is None:
            if len(self.splitters) > 64:
                self.splitters.clear()
            sp = self.splitters[peer] = FrameSplitter(stream=self.link.spec.scheme == "tcpin")
        return sp


class MavlinkEndpoint(StreamRequests):
    def __init__(self, vehicle, links: list[Link], t0_us: int, epoch_us: int,
                 record: Callable[..., None] | None = None,
                 signing: SigningPolicy | None = None, link_rate_B_s: float = DEFAULT_BUDGET_B_S):
        self.vehicle = vehicle
        self.signing = signing if signing is not None else SigningPolicy()
        self._drops_reported = 0
        self._drops_report_us = -SIGNING_REPORT_US
        self.system_id = vehicle.system_id
        self.telemetry = Telemetry(vehicle, vehicle.geo, epoch_us)
        self.links = [LinkState(l, self.system_id, t0_us, self.telemetry.streamable, link_rate_B_s) for l in links]
        self._budget_checked = False
        self._apply_signing()
        #: every socket of every link (the service adds its wake-up socket); see links.py
        self.selector: selectors.BaseSelector = selectors.DefaultSelector()
        for ls in self.links:
            ls.link.attach(self.selector, ls)
            ls.link.notice.console = lambda line, v=vehicle: v.console(line)  # whatever console it has then
        self.record = record or (lambda t, frames_, link=None: None)
        #: telemetry waits for this many bytes per link before it is sent (0: send at once);
        #: the service sets it at --speedup max only (see flush)
        self.coalesce_bytes = 0
        self.missions = MissionProtocol(self)
        self.t_us = t0_us
        self.wall_s = 0.0
        self.bad_frames = 0
        self.unknown_messages = 0
        self._text_id = 0
        self._published = False
        self.commands = CommandProtocol(self)
        self.param_protocol = ParamProtocol(self)
        #: message id -> handler (the command table is commands.py's, the mission one missions.py's)
        self.handlers: dict[int, Callable[[LinkState, object], None]] = {
            mav.MAVLINK_MSG_ID_COMMAND_LONG: lambda ls, m: self.commands.handle(ls, m, False),
            mav.MAVLINK_MSG_ID_COMMAND_INT: lambda ls, m: self.commands.handle(ls, m, True),
            mav.MAVLINK_MSG_ID_SET_MODE: self._set_mode_msg,
            mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self.param_protocol.request_list,
            mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self.param_protocol.request_read,
            mav.MAVLINK_MSG_ID_PARAM_SET: self.param_protocol.set,
            mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._setpoint_local,
            mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: self._setpoint_global,
            mav.MAVLINK_MSG_ID_MANUAL_CONTROL: self._manual_control,
            mav.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._request_data_stream,
            mav.MAVLINK_MSG_ID_TIMESYNC: self._timesync,
            mav.MAVLINK_MSG_ID_SETUP_SIGNING: self._setup_signing,
        }
        for mid in (mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
                    mav.MAVLINK_MSG_ID_MISSION_REQUEST, mav.MAVLINK_MSG_ID_MISSION_COUNT,
                    mav.MAVLINK_MSG_ID_MISSION_ITEM_INT, mav.MAVLINK_MSG_ID_MISSION_ITEM,
                    mav.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, mav.MAVLINK_MSG_ID_MISSION_ACK,
                    mav.MAVLINK_MSG_ID_MISSION_SET_CURRENT):
            self.handlers[mid] = lambda ls, m: self.missions.handle(ls, m, self.wall_s)

    # ================================================================ sockets
    def _link_of(self, sock) -> LinkState | None:
        for ls in self.links:
            if ls.link.owns(sock):
                return ls
        return None  # e.g. a client dropped earlier in this same iteration

    def next_due_us(self) -> int | None:
        """When the next telemetry is due, on the telemetry grid.

        Due times are rounded up to the grid of the fastest stream on any link (10 ms with
        PX4's defaults), as PX4's own mavlink loop sends what is due when it runs: a 30 Hz
        stream goes out at 40, 70, 100 ... ms (jitter below one grid step, the average
        rate exact) instead of costing the loop an extra stop (and a snapshot) per message."""
        nxt = grid = None
        for ls in self.links:  # one pass, no lists: the loop asks once per iteration
            sch = ls.schedule
            d = sch.next_due_us()
            if d is None:
                continue
            iv = sch.min_interval_us()
            if nxt is None or d < nxt:
                nxt = d
            if grid is None or iv < grid:
                grid = iv
        if nxt is None:
            return None
        return -(-nxt // grid) * grid

    # ================================================================ output
    def _queue(self, ls: LinkState, msgid: int, payload: bytes) -> None:
        ls.out.append(ls.framer.frame(msgid, P[msgid].crc_extra, payload))

    def reply(self, ls: LinkState, msgid: int, *values) -> None:
        """Queue one message (values in pymavlink's declared order) on one link."""
        self._queue(ls, msgid, P[msgid].payload(*values))

    def broadcast(self, msgid: int, *values) -> None:
        payload = P[msgid].payload(*values)
        for ls in self.links:
            self._queue(ls, msgid, payload)

    def flush(self, coalesce: bool = False) -> None:
        """Log what is queued and send it, several frames per datagram as PX4 does.

        With ``coalesce`` (telemetry at ``--speedup max``, where no client can tell 10 ms of
        simulation from the next) frames wait until a datagram is full (``coalesce_bytes``):
        the send syscalls were a fifth of the loop.  Replies to input are never held back:
        the input path flushes without coalescing, which sends everything pending first, so
        frames stay in order.  The tlog records every frame when it is queued."""
        t = self.t_us
        hold = self.coalesce_bytes if coalesce else 0
        for ls in self.links:
            out = ls.out
            if out:
                ls.out = []
                self.record(t, out, ls)  # sent frames name their link (the tlog's rate floor)
            if not ls.link.has_peers():
                ls.pending, ls.pending_size = [], 0
                continue
            if out:
                ls.pending.extend(out)
                ls.pending_size += sum(map(len, out))
            if not ls.pending or ls.pending_size < hold:
                continue
            if ls.pending_size <= MAX_DATAGRAM:  # all in one datagram (nearly always): no split
                ls.link.send(b"".join(ls.pending))
                ls.pending, ls.pending_size = [], 0
                continue
            chunk: list[bytes] = []
            size = 0
            for f in ls.pending:
                if size + len(f) > MAX_DATAGRAM and chunk:
                    ls.link.send(b"".join(chunk))
                    chunk, size = [], 0
                chunk.append(f)
                size += len(f)
            if chunk:
                ls.link.send(b"".join(chunk))
            ls.pending, ls.pending_size = [], 0

    # ================================================================ TelemetrySink
    def publish(self, snapshot, status) -> None:
        t = snapshot.t_us
        self.t_us = t
        if self.signing.enabled:
            self.signing.advance_clock(time.time())  # signing timestamps follow the wall clock (spec)
            dropped = self.signing.counters.dropped
            if dropped != self._drops_reported and t - self._drops_report_us >= SIGNING_REPORT_US:
                self._report_drops(t)
        if self.missions.busy:
            # an upload's retries and time-out must run while the client is silent too
            # (poll only runs when something arrives)
            self.missions.tick(time.monotonic())
        tel = self.telemetry
        tel.begin(snapshot, status)
        if not self._budget_checked:
            self._check_budgets()
        self._expire_client_rates()
        for ls in self.links:
            due = ls.schedule.due(t)
            if due:
                ls.framer.frame_each(due, tel.current, ls.out)
        self.flush(coalesce=True)

    def status_text(self, t_us: int, severity: int, text: str) -> None:
        self._text_id = (self._text_id % 65535) + 1
        for payload in codec.statustext_payloads(int(severity), text, self._text_id):
            for ls in self.links:
                self._queue(ls, mav.MAVLINK_MSG_ID_STATUSTEXT, payload)

    def close(self) -> None:
        try:
            self.flush()
        finally:
            for ls in self.links:
                ls.link.close()
            self.selector.close()

    def mission_item_reached(self, seq: int) -> None:
        self.broadcast(mav.MAVLINK_MSG_ID_MISSION_ITEM_REACHED, seq)

    def mission_current_changed(self) -> None:
        if self.telemetry.status is None:
            return
        v = self.vehicle
        self.broadcast(mav.MAVLINK_MSG_ID_MISSION_CURRENT, v.mission_seq, v.mission_total, v.mission_state,
                       1 if self.telemetry.status.mode == FlightMode.AUTO_MISSION else 0)

    def param_value_broadcast(self, name: str) -> None:
        self.param_protocol.broadcast(name)

    # ================================================================ input
    def poll(self, readable, t_us: int, wall_s: float) -> None:
        """Read every readable socket and handle its messages (at simulation time ``t_us``)."""
        self.t_us = t_us
        self.wall_s = wall_s
        if self.signing.enabled:
            self.signing.advance_clock(time.time())  # incoming timestamps are bounded by the wall clock
        for sock in readable:
            ls = self._link_of(sock)
            if ls is None:
                continue
            for peer, data in ls.link.poll(sock):
                self._datagram(ls, peer, data)
        self.missions.tick(wall_s)
        self.flush()

    def _datagram(self, ls: LinkState, peer, data: bytes) -> None:
        sp = ls.splitter(peer)
        before = sp.garbage_bytes
        frames_in = sp.feed(data)
        if sp.garbage_bytes > before:
            self.bad_frames += 1
        for fr in frames_in:
            try:
                msg = ls.decoder.decode(bytearray(fr))
            except Exception:  # CRC error, unknown id, short payload: pymavlink raises MAVError
                self.bad_frames += 1
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                self.bad_frames += 1
                continue
            if self.signing.enabled:
                verdict = self.signing.verify(fr)
                if not verdict.accepted:
                    continue  # unsigned, badly signed or replayed: counted by the policy
                if verdict is Verdict.SIGNED:  # with a key only a key holder becomes a peer
                    ls.link.admit(peer, self.wall_s)
            elif not isinstance(msg, mav.MAVLink_unknown):
                # a frame that passed its CRC (links.py); pymavlink cannot check the CRC of an
                # unknown message id (no CRC_EXTRA) and returns it anyway: random bytes do that
                ls.link.admit(peer, self.wall_s)
            ls.heard_wall_s = self.wall_s
            self.record(self.t_us, [redact_setup_signing(fr) if msg.get_msgId() == MSG_ID_SETUP_SIGNING else fr])
            self.handle(ls, msg)

    def handle(self, ls: LinkState, msg) -> None:
        mid = msg.get_msgId()
        h = self.handlers.get(mid)
        if h is None:
            self.unknown_messages += 1
            return
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.system_id) or tc not in (0, mav.MAV_COMP_ID_AUTOPILOT1):
            return
        if mid == mav.MAVLINK_MSG_ID_TIMESYNC and ts == 0 and msg.tc1 != 0:
            return
        h(ls, msg)

    @property
    def errors_comm(self) -> int:
        return self.bad_frames

    # ================================================================ modes
    def _set_mode_msg(self, ls: LinkState, msg) -> None:
        main, sub = px4.decode_custom_mode(msg.custom_mode)
        res = self.commands.set_mode(msg.base_mode, main, sub)
        if res.text:
            self.vehicle.say(res.severity, res.text)

    # ================================================================ setpoints
    def _setpoint_local(self, ls: LinkState, msg) -> None:
        v = self.vehicle
        self._fly_setpoint(lambda: setpoint_from_local(msg, v.snapshot))

    def _setpoint_global(self, ls: LinkState, msg) -> None:
        v = self.vehicle
        self._fly_setpoint(lambda: setpoint_from_global(msg, v.geo, v.home.alt_m))

    def _fly_setpoint(self, parse: Callable[[], Setpoint]) -> None:
        """Resolve a setpoint message and hand it to the flight logic; a bad one is rejected
        with a STATUSTEXT and the last good target kept."""
        v = self.vehicle
        try:
            sp = parse()
        except SetpointError as exc:
            v.say(Severity.WARNING, f"Offboard setpoint rejected: {exc}; keeping the last good target")
            return
        res = v.flight.offboard_setpoint(v.t_us, v.snapshot, sp)
        if res.text:
            v.say(res.severity, res.text)

    def _manual_control(self, ls: LinkState, msg) -> None:
        """MANUAL_CONTROL, scaled as PX4's mavlink_receiver does: x, y, r / 1000 and the throttle
        z in [0, 1000] as (z / 1000) * 2 - 1; INT16_MAX marks an unused axis (centred)."""
        if msg.target not in (0, self.system_id):
            return
        v = self.vehicle

        def axis(raw: int, throttle: bool = False) -> float:
            if raw == INT16_MAX:
                return 0.0
            u = raw / 1000.0
            return max(-1.0, min(1.0, u * 2.0 - 1.0 if throttle else u))
        v.flight.manual_input(v.t_us, v.snapshot, Sticks(axis(msg.x), axis(msg.y), axis(msg.z, True), axis(msg.r)))

    # ================================================================ signing
    def _apply_signing(self) -> None:
        """Sign everything sent (each link with its own link id), or nothing."""
        policy = self.signing
        for link_id, ls in enumerate(self.links):
            ls.framer.sign = (lambda frame, lid=link_id: policy.trailer(frame, lid)) if policy.enabled else None

    def _report_drops(self, t_us: int) -> None:
        c = self.signing.counters
        self._drops_reported, self._drops_report_us = c.dropped, t_us
        self.vehicle.say(Severity.WARNING, f"Signing: dropped {c.dropped} messages so far (unsigned {c.dropped_unsigned}, "
                            f"bad signature {c.dropped_bad_signature}, replayed {c.dropped_replay}, "
                            f"too far ahead {c.dropped_future})")

    def _setup_signing(self, ls: LinkState, msg) -> None:
        if msg.target_system != self.system_id:  # a key is never taken from a broadcast
            return
        self.signing.advance_clock(time.time())  # the wall clock bounds initial_timestamp
        res = self.signing.setup_signing(msg.secret_key, msg.initial_timestamp, armed=self.vehicle.flight.armed)
        self._apply_signing()
        self.vehicle.say(Severity.INFO if res.accepted else Severity.WARNING, res.text)

    def _timesync(self, ls: LinkState, msg) -> None:
        if msg.tc1 == 0:  # a request: answer with our clock (simulation time, ns)
            self.reply(ls, mav.MAVLINK_MSG_ID_TIMESYNC, self.t_us * 1000, msg.ts1)

