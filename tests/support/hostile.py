"""Shared pieces of the issue-11 link campaigns (tests/hardening/test_hardening_links.py, _peers.py,
_bandwidth.py): how the legitimate client's service is measured, in the vehicle's own time.

``served`` counts one stream's messages against their own ``time_boot_ms``: the rate per
*simulated* second is what the vehicle promised (it holds on a loaded machine, where a wall
rate would not), and the simulated/wall ratio is reported as the pacing figure, never
asserted (no timed assertions).
"""

from __future__ import annotations

import re
import resource
import socket
import time
from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

M = mavutil.mavlink


def raise_nofile() -> int:
    """RLIMIT_NOFILE soft limit up to the hard one (for campaigns beyond 1024 descriptors)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < hard:
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    return resource.getrlimit(resource.RLIMIT_NOFILE)[0]


def encoder(sysid: int, key: bytes | None = None, link_id: int = 0) -> mavlink2.MAVLink:
    """A pymavlink MAVLink 2 encoder of its own (any system id); with ``key``, signing its frames
    on ``link_id``, stamped from the wall clock as a GCS does (10 us units since 2015-01-01)."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    return mav


@dataclass
class Served:
    messages: int
    rate_hz: float  # per simulated second, from the messages' own time_boot_ms
    pacing: float  # simulated seconds per wall second over the window (reported only)

    def __str__(self) -> str:
        return f"{self.messages} msgs, {self.rate_hz:.1f} Hz vehicle time, pacing {self.pacing:.2f}x"


def served(client, mtype: str, wall_s: float, *, pump=None) -> Served:
    """Receive for ``wall_s`` (calling ``pump()`` between receives, e.g. to attack or send a
    heartbeat) and measure the rate of ``mtype`` in vehicle time."""
    drain_end = time.time() + 5.0  # what queued while the test was busy would fake a fast pace
    while time.time() < drain_end and client.recv(0.002) is not None:
        pass
    stamps = []
    w0, t0 = time.time(), client.t_ms
    end = w0 + wall_s
    while time.time() < end:
        if pump is not None:
            pump()
        m = client.recv(0.05)
        if m is not None and m.get_type() == mtype:
            stamps.append(m.time_boot_ms)
    wall = time.time() - w0
    span_s = (stamps[-1] - stamps[0]) / 1000 if len(stamps) > 1 else 0.0
    rate = (len(stamps) - 1) / span_s if span_s > 0 else 0.0
    return Served(len(stamps), rate, (client.t_ms - t0) / 1000 / wall if wall > 0 else 0.0)


def stop_stats(log: str, scheme: str) -> dict[str, int]:
    """The counters of the stop line of the first link whose URL contains ``scheme``."""
    for line in log.splitlines():
        if line.startswith("tiltrotor-sitl: MAVLink ") and scheme in line:
            return {k.replace(" ", "_"): int(v) for v, k in
                    re.findall(r"(\d+) (accepted|refused|evicted|dropped \(not reading\)|dropped \(send error\)|"
                               r"datagrams in|admitted|expired)", line)}
    raise AssertionError(f"no stop line for {scheme} in:\n{log[-2000:]}")


class RawMav:
    """A MAVLink 2 encoder on its own UDP socket (optionally signing with ``key``)."""

    def __init__(self, addr, key: bytes | None = None, sysid: int = 250, link_id: int = 3):
        self.addr = addr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = encoder(sysid, key, link_id)
        self.bytes_out = 0
        self.bytes_in = 0

    def send(self, msg) -> None:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.raw(data)

    def raw(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.addr)
            self.bytes_out += len(data)
        except OSError:
            pass

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def drain(self) -> int:
        """Read whatever arrived (counted in bytes_in); returns the bytes read now."""
        got = 0
        for _ in range(10_000):
            try:
                got += len(self.sock.recv(65535))
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable and the like
                continue
        self.bytes_in += got
        return got

    def close(self) -> None:
        self.sock.close()


class UdpGcs(RawMav):
    """A ground station on a plain UDP socket: HEARTBEAT at 1 Hz (wall, as QGC and MAVProxy),
    optionally signed; keeps the ``time_boot_ms`` of every LOCAL_POSITION_NED it receives."""

    def __init__(self, addr, key: bytes | None = None, sysid: int = 255, link_id: int = 1):
        super().__init__(addr, key, sysid, link_id)
        self.dec = mavlink2.MAVLink(None)
        self.dec.robust_parsing = True
        self.next_hb = 0.0
        self.stamps: list[int] = []
        self.types: set[str] = set()

    def pump(self) -> None:
        now = time.time()
        if now >= self.next_hb:
            self.next_hb = now + 1.0
            self.heartbeat()
        for _ in range(2000):
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue
            self.bytes_in += len(data)
            for m in self.dec.parse_buffer(data) or []:
                t = m.get_type()
                self.types.add(t)
                if t == "LOCAL_POSITION_NED":
                    self.stamps.append(m.time_boot_ms)

    def request(self, msgid: int, hz: float) -> None:
        self.send(self.mav.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msgid, 1e6 / hz,
                                               0, 0, 0, 0, 0))

    def rate_since(self, i0: int) -> float:
        st = self.stamps[i0:]
        return (len(st) - 1) / ((st[-1] - st[0]) / 1000) if len(st) > 2 and st[-1] > st[0] else 0.0
