"""Issue 11, class 1: TCP clients cannot kill the vehicle or its pacing (the real service).

Found: a client that stops reading killed the service (4.6 min at default rates, 4 s after one
rate request); so did a client resetting while telemetry was sent, and ~1000 connections
(select() fails at fd 1024); 250 non-reading clients dragged pacing to 0.55-0.69x.

The campaign (each against `tiltrotor-sitl run` with a `tcpin` link, a legitimate UDP client
measured in the vehicle's own time, see tests/support/hostile.py):

* N non-reading clients that first raise a stream rate, for N in 1, 4, 12: each is dropped
  once it is MAX_CLIENT_BUFFER behind (its stream ends), clients beyond the cap are refused;
* 40 clients resetting (SO_LINGER 0) at random moments, some mid-frame, some in pairs;
* connection storms of 250 and 1100 concurrent sockets (beyond FD_SETSIZE) next to a legitimate
  TCP ground station that keeps its slot;
* the service itself with every descriptor above 1024 (tests/support/highfd.py), where the cap
  refuses the fifth of five talking clients.

Every round: the service is alive, the legitimate client's stream keeps its configured rate in
vehicle time (50 Hz LOCAL_POSITION_NED, within 10 %), and the stop line's counters add up.
"""

from __future__ import annotations

import random
import selectors
import socket
import struct
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from support.service import ServiceProc
from support.hostile import M, raise_nofile, served, stop_stats
from support.net import free_port

SPEEDUP = 5
LPN_HZ = 50
REPORT: list[str] = []
SUPPORT = Path(__file__).resolve().parents[1] / "support"
_ENC = mavutil.mavlink.MAVLink(None, srcSystem=240, srcComponent=190)


def _frame(msg) -> bytes:
    return msg.pack(_ENC)


HEARTBEAT = _frame(_ENC.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
#: an unauthenticated rate request: ATTITUDE_QUATERNION at 1 kHz (the budget grants what is left)
RATE_REQUEST = _frame(_ENC.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 1000, 0, 0, 0, 0, 0))


def _service(tmp, *extra, python_args=(), profile="gcs"):
    port = free_port()
    svc = ServiceProc(tmp, "--mavlink", f"{profile}@tcpin:127.0.0.1:{port}", *extra, speedup=SPEEDUP,
                      profile="minimal", python_args=python_args)
    c = svc.client
    svc.up()
    c.set_interval(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, LPN_HZ)
    svc.tcp_port = port
    return svc


def _check_served(svc, what: str, wall_s: float = 2.0, pump=None) -> None:
    s = served(svc.client, "LOCAL_POSITION_NED", wall_s, pump=pump)
    assert svc.alive(), svc.log()[-2000:]
    assert s.messages > 10 and abs(s.rate_hz - LPN_HZ) < 0.1 * LPN_HZ, (what, str(s))
    REPORT.append(f"  {what}: legit UDP client {s}")


def _connect(port: int, rcvbuf: int | None = None) -> socket.socket:
    s = socket.socket()
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.settimeout(5)
    s.connect(("127.0.0.1", port))
    return s


def _stream_ends(s: socket.socket, limit_bytes: int = 64 << 20, wall_s: float = 30.0) -> int | None:
    """Read until EOF: the bytes read, or None if the stream goes on (the client was kept)."""
    s.settimeout(0.5)
    got = 0
    end = time.time() + wall_s
    while time.time() < end and got < limit_bytes:
        try:
            data = s.recv(1 << 20)
        except socket.timeout:
            continue
        except OSError:  # reset: ended as well
            return got
        if not data:
            return got
        got += len(data)
    return None


def _wait_sim(svc, sim_s: float) -> None:
    """Let ``sim_s`` of vehicle time pass (the legit client's clock), draining its socket."""
    c = svc.client
    target = c.t_ms + int(sim_s * 1000)
    c.wait(lambda m: c.t_ms >= target, 30 + 2 * sim_s / SPEEDUP * 10, f"{sim_s} s of vehicle time")


def test_non_reading_clients_are_dropped_never_the_vehicle(tmp_path):
    svc = _service(tmp_path)
    try:
        total = 0
        for n in (1, 4, 12):
            socks = [_connect(svc.tcp_port, rcvbuf=4096) for _ in range(n)]
            for s in socks:  # a rate request each (the found kill: 4 s after one), then never read
                try:
                    s.sendall(HEARTBEAT + RATE_REQUEST)
                except OSError:  # refused beyond the cap: closed by the service already
                    pass
            # ~80 kB per simulated second per client (the link budget): 30 s is ~2.4 MB,
            # far beyond MAX_CLIENT_BUFFER plus the kernel's buffers
            _wait_sim(svc, 30)
            _check_served(svc, f"{n} non-reading TCP clients")
            ended = [_stream_ends(s) for s in socks]
            assert all(e is not None for e in ended), f"kept a non-reading client: {ended}"
            REPORT.append(f"    each stream ended after {min(ended)}..{max(ended)} bytes")
            for s in socks:
                s.close()
            total += n
        _check_served(svc, "after the non-reading rounds")
    finally:
        svc.close()
    st = stop_stats(svc.log(), "tcpin")
    REPORT.append(f"  stop line: {st}")
    assert st["accepted"] + st["refused"] == total
    assert st["dropped_(not_reading)"] >= 1 + 4 + 4  # every accepted one, bar those evicted
    assert st["dropped_(not_reading)"] + st["evicted"] == st["accepted"]
    assert "Traceback" not in svc.log()


def test_resets_at_random_moments(tmp_path):
    rng = random.Random(11)
    svc = _service(tmp_path)
    linger0 = struct.pack("ii", 1, 0)
    try:
        for i in range(40):
            pair = [_connect(svc.tcp_port) for _ in range(1 + (i % 3 == 0))]
            for s in pair:
                if rng.random() < 0.5:
                    s.sendall(HEARTBEAT + (RATE_REQUEST if rng.random() < 0.3 else b""))
                if rng.random() < 0.3:
                    s.sendall(HEARTBEAT[:rng.randrange(1, len(HEARTBEAT))])  # a torn frame
                s.settimeout(0.05)
                want = rng.randrange(0, 40_000)
                got = 0
                t_end = time.time() + rng.uniform(0, 0.3)
                while got < want and time.time() < t_end:
                    try:
                        got += len(s.recv(4096))
                    except (socket.timeout, OSError):
                        break
                s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, linger0)  # close = RST
                s.close()
            svc.client.recv(0.01)
        _check_served(svc, "40 rounds of RST at random moments")
    finally:
        svc.close()
    st = stop_stats(svc.log(), "tcpin")
    REPORT.append(f"  stop line: {st}")
    # a client reset before the service took it from the listen queue may never be counted
    assert 40 + 14 - 2 <= st["accepted"] + st["refused"] <= 40 + 14
    assert "Traceback" not in svc.log()


class _TcpGcs:
    """A legitimate TCP ground station: HEARTBEAT at 1 Hz (wall), LOCAL_POSITION_NED read."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, dialect="common",
                                               retries=0)
        self.next_hb = 0.0
        self.stamps: list[int] = []

    def pump(self) -> None:
        now = time.time()
        if now >= self.next_hb:
            self.next_hb = now + 1.0
            self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        for _ in range(200):
            m = self.conn.recv_match(blocking=False)
            if m is None:
                break
            if m.get_type() == "LOCAL_POSITION_NED":
                self.stamps.append(m.time_boot_ms)

    def rate_since(self, i0: int) -> float:
        st = self.stamps[i0:]
        return (len(st) - 1) / ((st[-1] - st[0]) / 1000) if len(st) > 2 and st[-1] > st[0] else 0.0


def test_connection_storms_beyond_1024_descriptors(tmp_path):
    limit = raise_nofile()
    counts = [n for n in (250, 1100) if n + 64 < limit]
    svc = _service(tmp_path, profile="minimal")
    gcs = _TcpGcs(svc.tcp_port)
    try:
        gcs.conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                       1e6 / LPN_HZ, 0, 0, 0, 0, 0)
        served(svc.client, "LOCAL_POSITION_NED", 1.0, pump=gcs.pump)
        for n in counts:
            sel = selectors.DefaultSelector()
            storm = []
            for _ in range(n):  # non-blocking connects: all of them in flight at once
                s = socket.socket()
                s.setblocking(False)
                s.connect_ex(("127.0.0.1", svc.tcp_port))
                storm.append(s)
                sel.register(s, selectors.EVENT_READ)
            i0 = len(gcs.stamps)
            _check_served(svc, f"storm of {n} never-reading connections", wall_s=4.0, pump=gcs.pump)
            rate = gcs.rate_since(i0)
            assert abs(rate - LPN_HZ) < 0.1 * LPN_HZ, f"the TCP ground station lost its stream: {rate:.1f} Hz"
            REPORT.append(f"    the talking TCP ground station kept its slot: {rate:.1f} Hz vehicle time")
            ended = sum(1 for key, _ in sel.select(5) if _stream_ends(key.fileobj, 1 << 20, 2.0) is not None)
            REPORT.append(f"    {ended} of {n} storm sockets already closed by the service")
            for s in storm:
                s.close()
            sel.close()
        _check_served(svc, "after the storms", pump=gcs.pump)
    finally:
        gcs.conn.close()
        svc.close()
    st = stop_stats(svc.log(), "tcpin")
    REPORT.append(f"  stop line: {st}")
    assert st["accepted"] + st["refused"] >= 1 + sum(counts) - 8  # a few may still sit in the listen queue
    assert "Traceback" not in svc.log()


def test_descriptors_above_1024_and_the_client_cap(tmp_path):
    """Every socket of the service above FD_SETSIZE (select() would raise ValueError): it
    serves; five clients that talk: four are served, the fifth is refused at once."""
    if raise_nofile() < 1300:
        pytest.skip("RLIMIT_NOFILE hard limit below 1300")
    svc = _service(tmp_path, python_args=(str(SUPPORT / "highfd.py"), "1100"), profile="minimal")
    conns = []
    try:
        _check_served(svc, "service with every descriptor above 1100")
        for i in range(4):
            gcs = _TcpGcs(svc.tcp_port)
            conns.append(gcs)
            if i == 0:  # the link's schedule is shared by its clients: one request serves all
                gcs.conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / LPN_HZ, 0, 0, 0, 0, 0)
            end = time.time() + 10
            while not gcs.stamps and time.time() < end:
                for g in conns:
                    g.pump()
                time.sleep(0.01)
            assert gcs.stamps, f"client {i} got nothing"
        settle = time.time() + 0.5  # every one's HEARTBEAT read: all four have proven themselves
        while time.time() < settle:
            for g in conns:
                g.pump()
            time.sleep(0.01)
        fifth = _connect(svc.tcp_port)
        fifth.sendall(HEARTBEAT)
        assert _stream_ends(fifth, 1 << 20, 10.0) == 0  # closed at once, nothing sent
        fifth.close()
        i0 = [len(g.stamps) for g in conns]
        _check_served(svc, "four talking TCP clients, a fifth refused", pump=lambda: [g.pump() for g in conns])
        for g, i in zip(conns, i0):
            assert abs(g.rate_since(i) - LPN_HZ) < 0.1 * LPN_HZ
    finally:
        for g in conns:
            g.conn.close()
        svc.close()
    st = stop_stats(svc.log(), "tcpin")
    assert st["accepted"] == 4 and st["refused"] == 1, st
    assert "refused: 4 clients are connected" in svc.log()
    assert "Traceback" not in svc.log()


@pytest.mark.parametrize("how", ["reset", "not reading"])
def test_a_dropped_client_leaves_the_selector_before_its_socket_closes(how):
    """The found ValueError: the link closed a client during a send while the loop still waited
    on it.  In process, on real sockets: after the drop the selector holds only the server,
    and waiting on it works."""
    from tiltrotor_sitl.mavlink.links import LinkSpec
    from tiltrotor_sitl.mavlink.tcp_link import TcpServerLink

    sel = selectors.DefaultSelector()
    link = TcpServerLink(LinkSpec("tcpin", "127.0.0.1", 0, "gcs"), max_buffer=4096)
    link.attach(sel, "link")
    c = _connect(link.local[1], rcvbuf=4096)
    try:
        end = time.time() + 10
        while not link.clients and time.time() < end:
            for key, _ in sel.select(0.1):
                link.poll(key.fileobj)
        (server_side,) = link.clients
        assert len(sel.get_map()) == 2
        if how == "reset":
            c.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            c.close()
        for _ in range(2000):  # until the link drops it (an error, or the buffer limit)
            link.send(b"\xfd" + bytes(1399))
            if not link.clients:
                break
            time.sleep(0.001)
        assert not link.clients and server_side.fileno() == -1
        assert [k.fileobj for k in sel.get_map().values()] == [link.server]
        sel.select(0)  # select() on the closed socket raised ValueError before
        assert (link.dropped_error if how == "reset" else link.dropped_slow) == 1
    finally:
        c.close()
        link.close()
        assert not sel.get_map()
        sel.close()


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "TCP links (README Hardening report, class 1):", *REPORT]))
