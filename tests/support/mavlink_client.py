"""The pymavlink test client: a real UDP socket on 127.0.0.1 (an ephemeral port, so tests can
run next to each other) that keeps what it has seen, timed by the vehicle's own clock
(``time_boot_ms``).  The service it talks to: ``support.service``."""

from __future__ import annotations

import math
import socket
import time

from pymavlink import mavutil

from support.setpoint_streamer import PERIOD_S, SetpointStreamer


class Client:
    """A pymavlink client that keeps what it has seen: the vehicle's latest simulation time
    (from any time_boot_ms / time_usec), heartbeats, STATUSTEXTs, the last message of each type."""

    def __init__(self, system_id: int = 255, component_id: int = 190):
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=system_id,
                                               source_component=component_id, dialect="common")
        self.port = self.conn.port.getsockname()[1]
        # at --speedup 25 the API link is ~9000 messages/s: give the kernel room to queue them
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
        self.t_ms = 0
        self.last: dict[str, object] = {}
        self.texts: list[tuple[int, int, str]] = []  # (t_ms, severity, text)
        self.heartbeats: list[tuple[int, object]] = []
        self.sysids: set[int] = set()
        self.target = 1
        #: called with every message received (after the client noted it)
        self.listeners = []
        #: called before every receive: a setpoint streamer keeps streaming while any wait runs
        self.tick = None
        #: the setpoint streamer process (stream_setpoints), which repeats the last setpoint sent
        self.streamer: SetpointStreamer | None = None
        self._chunks: dict[int, dict[int, str]] = {}

    @property
    def mav(self):
        return self.conn.mav

    def _note(self, m) -> None:
        t = m.get_type()
        if t == "BAD_DATA":
            return
        self.sysids.add(m.get_srcSystem())
        tb = getattr(m, "time_boot_ms", None)
        if tb is not None and t != "SYSTEM_TIME":
            self.t_ms = max(self.t_ms, tb)
        self.last[t] = m
        if t == "STATUSTEXT":
            # MAVLink 2 chunked STATUSTEXT (id != 0): reassemble; the last chunk is shorter than 50
            if getattr(m, "id", 0):
                part = self._chunks.setdefault(m.id, {})
                part[m.chunk_seq] = m.text
                if len(m.text) < 50:
                    text = "".join(part[k] for k in sorted(part))
                    del self._chunks[m.id]
                    self.texts.append((self.t_ms, m.severity, text))
            else:
                self.texts.append((self.t_ms, m.severity, m.text))
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.heartbeats.append((self.t_ms, m))
        for fn in self.listeners:
            fn(m)

    def recv(self, timeout: float = 0.5):
        if self.tick is not None:
            self.tick()
        m = self.conn.recv_match(blocking=True, timeout=timeout)
        if m is not None:
            self._note(m)
        return m

    def wait(self, pred, timeout: float = 10.0, what: str = "condition"):
        """Pump messages until pred(msg) is truthy (it sees every message); wall-clock timeout."""
        end = time.time() + timeout
        while time.time() < end:
            m = self.recv(min(0.05 if self.tick else 0.5, max(0.01, end - time.time())))
            if m is not None and pred(m):
                return m
        raise AssertionError(f"timed out after {timeout} s waiting for {what}; last texts: {self.texts[-5:]}")

    def wait_type(self, mtype: str, timeout: float = 10.0, cond=lambda m: True):
        return self.wait(lambda m: m.get_type() == mtype and cond(m), timeout, mtype)

    def wait_sim(self, t_ms: int, timeout: float = 30.0) -> None:
        self.wait(lambda m: self.t_ms >= t_ms, timeout, f"sim time {t_ms} ms")

    def command(self, cmd: int, *params, timeout: float = 15.0, attempts: int = 3):
        """COMMAND_LONG with retransmission, as MAVSDK and QGC do (confirmation counts up):
        over UDP an ACK can be lost when this Python client falls behind a fast stream."""
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(attempts):
            self.mav.command_long_send(self.target, 1, cmd, confirmation, *p)
            try:
                return self.wait_type("COMMAND_ACK", timeout / attempts, lambda m: m.command == cmd)
            except AssertionError:
                if confirmation == attempts - 1:
                    raise

    def commands(self, *specs, timeout: float = 30.0, resend_s: float = 3.0) -> list:
        """Several COMMAND_LONGs sent back to back, then their ACKs (one per command id, in order).

        For steps whose gap is bounded in *vehicle* time (arm, then take off before
        COM_DISARM_PRFLT auto-disarms): the vehicle handles the frames of one socket in order,
        so the second runs right after the first, however far this client lags the vehicle.
        ``specs``: (command, param1, ...) tuples; an unanswered command is sent again."""
        acks: dict[int, object] = {}
        confirmation: dict[int, int] = {spec[0]: 0 for spec in specs}

        def send_missing() -> None:
            for cmd, *params in specs:
                if cmd not in acks:
                    p = list(params) + [0.0] * (7 - len(params))
                    self.mav.command_long_send(self.target, 1, cmd, confirmation[cmd], *p)
                    confirmation[cmd] += 1

        def take(m) -> bool:
            if m.get_type() == "COMMAND_ACK" and m.command in confirmation and m.command not in acks:
                acks[m.command] = m
            return len(acks) == len(confirmation)

        end = time.monotonic() + timeout
        while True:
            send_missing()
            try:
                self.wait(take, min(resend_s, max(0.01, end - time.monotonic())), "COMMAND_ACKs")
                return [acks[spec[0]] for spec in specs]
            except AssertionError:
                if time.monotonic() >= end:
                    raise

    def set_mode(self, name: str, timeout: float = 15.0):
        base, main, sub = mavutil.px4_map[name]
        return self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, base, main, sub, timeout=timeout)

    def mode(self) -> str:
        hb = self.last.get("HEARTBEAT")
        return mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) if hb else ""

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def set_interval(self, msgid: int, hz: float) -> None:
        ack = self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz if hz > 0 else -1)
        assert ack.result == 0, ack

    def send_position_target(self, n, e, d, vn=0.0, ve=0.0, vd=0.0, mask=0b0000_1101_1100_0000,
                             frame=mavutil.mavlink.MAV_FRAME_LOCAL_NED, yaw=0.0, acc_ned=(0.0, 0.0, 0.0),
                             stream: bool = True):
        """Stamped with the vehicle's clock as this client last saw it (the vehicle extrapolates a
        late setpoint from its stamp: flight/offboard.py setpoint_anchor_us).  With a streamer
        running, it repeats this setpoint from now on; ``stream=False`` for a setpoint sent once
        (a bad one the test throws at the vehicle)."""
        fields = [self.t_ms, self.target, 1, frame, mask, n, e, d, vn, ve, vd, *acc_ned, yaw, 0]
        self.mav.set_position_target_local_ned_send(*fields)
        if self.streamer is not None and stream:
            self.streamer.set(fields)

    def stream_setpoints(self, period_s: float = PERIOD_S) -> SetpointStreamer:
        """From now on a child process repeats the last setpoint sent every ``period_s`` of wall
        time, from this client's socket, to the vehicle this client last heard from (the
        harness rule: support/setpoint_streamer.py).  ``stop_streaming`` ends it."""
        if self.streamer is None:
            alive = self.conn.clients_last_alive  # pymavlink's udpin: the peers heard, when last
            vehicle = max(alive, key=alive.get)
            self.streamer = SetpointStreamer(self.conn.port, vehicle, self.mav.srcSystem, period_s)
        return self.streamer

    def stop_streaming(self) -> int:
        """End the streamer; how many setpoints it sent (0 without one)."""
        streamer, self.streamer = self.streamer, None
        return streamer.stop() if streamer is not None else 0

    def fetch_params(self, timeout: float = 15.0) -> dict:
        """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ for any index lost on the way (as QGC does)."""
        got: dict[int, object] = {}
        count = [None]

        def take(m):
            if m.get_type() == "PARAM_VALUE":
                got[m.param_index] = m
                count[0] = m.param_count
            return count[0] is not None and len(got) >= count[0]

        self.mav.param_request_list_send(self.target, 1)
        end = time.time() + timeout
        while time.time() < end:
            try:
                self.wait(take, min(2.0, end - time.time()), "PARAM_VALUE")
                return got
            except AssertionError:
                if count[0] is None:
                    self.mav.param_request_list_send(self.target, 1)
                    continue
                for i in range(count[0]):
                    if i not in got:
                        self.mav.param_request_read_send(self.target, 1, b"", i)
        raise AssertionError(f"parameters incomplete: {len(got)} of {count[0]}")

    def close(self) -> None:
        self.stop_streaming()
        self.conn.close()


def circle_ned(t_s: float, radius: float = 5.0, omega: float = 0.1, center_enu=(0.0, 0.0), alt: float = 3.0):
    """The paper's circle (eqs. 5-7: x = r cos wt, y = r sin wt in ENU) as NED position and velocity."""
    (n, e, d), (vn, ve, vd), _ = circle_ned_pva(t_s, radius, omega, center_enu, alt)
    return (n, e, d), (vn, ve, vd)


def circle_ned_pva(t_s: float, radius: float = 5.0, omega: float = 0.1, center_enu=(0.0, 0.0), alt: float = 3.0):
    """The circle's NED position, velocity and (centripetal) acceleration, -omega^2 (p - centre)."""
    c, s = math.cos(omega * t_s), math.sin(omega * t_s)
    x, y = center_enu[0] + radius * c, center_enu[1] + radius * s
    vx, vy = -radius * omega * s, radius * omega * c
    ax, ay = -radius * omega ** 2 * c, -radius * omega ** 2 * s
    return (y, x, -alt), (vy, vx, 0.0), (ay, ax, 0.0)
