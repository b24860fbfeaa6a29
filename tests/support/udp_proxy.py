"""A small UDP proxy that impairs traffic between a client and the vehicle service.

    client  <->  [client_port]  proxy  [service_port]  <->  service

* The client sends to ``proxy.client_port``; the proxy learns the client's address from the
  first datagram (or is told one: ``client_addr``, for a client that listens, e.g.
  pymavlink ``udpin:``).
* The service sends to ``proxy.service_port`` (give it ``--mavlink udpout:127.0.0.1:<service_port>``);
  the proxy learns the service's address from the first datagram (or is told one:
  ``service_addr``, for a service link that listens, ``udpin:``).

Each direction has its own :class:`Impairment` (loss, duplication, reordering, delay with
jitter), drawn from one seeded ``random.Random`` so a run is reproducible, and its own
:class:`Counters`.  Impairments can be changed while the proxy runs (``proxy.set(...)``),
e.g. ``loss=1.0`` to cut a link and ``loss=0.0`` to restore it.

One daemon thread does all the work with ``select``; the proxy is a context manager.
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field, replace

#: direction names
TO_SERVICE = "to_service"  # client -> service
TO_CLIENT = "to_client"  # service -> client
DIRECTIONS = (TO_SERVICE, TO_CLIENT)


@dataclass(frozen=True)
class Impairment:
    """What happens to each datagram in one direction (probabilities are per datagram)."""

    loss: float = 0.0
    duplicate: float = 0.0
    #: probability that a datagram is held back and sent after the next one
    reorder: float = 0.0
    delay_s: float = 0.0
    #: uniform extra delay in [0, jitter_s]; jitter larger than the spacing also reorders
    jitter_s: float = 0.0

    def __post_init__(self):
        for name in ("loss", "duplicate", "reorder"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"Impairment.{name} = {p}: a probability must be in [0, 1]")
        if self.delay_s < 0 or self.jitter_s < 0:
            raise ValueError("Impairment delays must be >= 0")


@dataclass
class Counters:
    received: int = 0
    forwarded: int = 0  # datagrams sent on (duplicates included)
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    delayed: int = 0
    #: datagrams that arrived before the far side's address was known
    no_destination: int = 0
    bytes_received: int = 0

    def snapshot(self) -> "Counters":
        return replace(self)


@dataclass(order=True)
class _Pending:
    release_s: float
    order: int
    data: bytes = field(compare=False)
    direction: str = field(compare=False)


class UdpProxy:
    def __init__(self, *, service_addr: tuple[str, int] | None = None,
                 client_addr: tuple[str, int] | None = None, seed: int = 0,
                 to_service: Impairment | None = None, to_client: Impairment | None = None,
                 host: str = "127.0.0.1"):
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._imp = {TO_SERVICE: to_service or Impairment(), TO_CLIENT: to_client or Impairment()}
        self.counters = {d: Counters() for d in DIRECTIONS}
        self._dest = {TO_SERVICE: service_addr, TO_CLIENT: client_addr}
        self._fixed = {TO_SERVICE: service_addr is not None, TO_CLIENT: client_addr is not None}
        self._client_sock = self._udp(host)
        self._service_sock = self._udp(host)
        self.client_port: int = self._client_sock.getsockname()[1]
        self.service_port: int = self._service_sock.getsockname()[1]
        self._held: dict[str, _Pending | None] = {d: None for d in DIRECTIONS}
        self._queue: list[_Pending] = []
        self._order = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @staticmethod
    def _udp(host: str) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)
        s.bind((host, 0))
        s.setblocking(False)
        return s

    # -- control ------------------------------------------------------------------------
    def set(self, direction: str, **changes) -> None:
        """Change one direction's impairment while running, e.g. ``set(TO_SERVICE, loss=1.0)``."""
        if direction not in DIRECTIONS:
            raise ValueError(f"direction {direction!r}: use {TO_SERVICE!r} or {TO_CLIENT!r}")
        with self._lock:
            self._imp[direction] = replace(self._imp[direction], **changes)

    def impairment(self, direction: str) -> Impairment:
        with self._lock:
            return self._imp[direction]

    def stats(self) -> dict[str, Counters]:
        with self._lock:
            return {d: c.snapshot() for d, c in self.counters.items()}

    def start(self) -> "UdpProxy":
        self._thread = threading.Thread(target=self._run, name="udp-proxy", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._client_sock.close()
        self._service_sock.close()

    def __enter__(self) -> "UdpProxy":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the loop -----------------------------------------------------------------------
    def _out_sock(self, direction: str) -> socket.socket:
        return self._service_sock if direction == TO_SERVICE else self._client_sock

    def _send(self, p: _Pending) -> None:
        dest = self._dest[p.direction]
        c = self.counters[p.direction]
        if dest is None:
            c.no_destination += 1
            return
        try:
            self._out_sock(p.direction).sendto(p.data, dest)
            c.forwarded += 1
        except OSError:  # nobody listening (ICMP refused) counts as a loss, as on a network
            c.dropped += 1

    def _schedule(self, data: bytes, direction: str, now: float, imp: Impairment) -> None:
        delay = imp.delay_s + (self._rng.uniform(0.0, imp.jitter_s) if imp.jitter_s else 0.0)
        if delay > 0:
            self.counters[direction].delayed += 1
        self._order += 1
        p = _Pending(now + delay, self._order, data, direction)
        if delay > 0:
            heapq.heappush(self._queue, p)
        else:
            self._send(p)

    def _ingest(self, data: bytes, addr: tuple[str, int], direction: str, now: float) -> None:
        back = TO_CLIENT if direction == TO_SERVICE else TO_SERVICE
        if not self._fixed[back]:
            self._dest[back] = addr  # answer whoever talked to us last
        c = self.counters[direction]
        c.received += 1
        c.bytes_received += len(data)
        imp = self._imp[direction]
        rng = self._rng
        if imp.loss and rng.random() < imp.loss:
            c.dropped += 1
            return
        copies = 1
        if imp.duplicate and rng.random() < imp.duplicate:
            copies = 2
            c.duplicated += 1
        held = self._held[direction]
        if held is None and imp.reorder and rng.random() < imp.reorder:
            # hold this one back; it goes out right after the next datagram
            c.reordered += 1
            self._held[direction] = _Pending(now, 0, data, direction)
            if copies == 2:
                self._schedule(data, direction, now, imp)
            return
        for _ in range(copies):
            self._schedule(data, direction, now, imp)
        if held is not None:
            self._held[direction] = None
            self._schedule(held.data, direction, now, imp)

    def _flush_held(self, now: float) -> None:
        # a held datagram waits at most 50 ms for a successor, so a quiet link is not stalled
        for d in DIRECTIONS:
            held = self._held[d]
            if held is not None and now - held.release_s > 0.05:
                self._held[d] = None
                self._schedule(held.data, d, now, self._imp[d])

    def _run(self) -> None:
        socks = {self._client_sock: TO_SERVICE, self._service_sock: TO_CLIENT}
        while not self._stop.is_set():
            now = time.monotonic()
            timeout = 0.02
            if self._queue:
                timeout = max(0.0, min(timeout, self._queue[0].release_s - now))
            try:
                ready, _, _ = select.select(list(socks), [], [], timeout)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            with self._lock:
                for s in ready:
                    direction = socks[s]
                    for _ in range(512):
                        try:
                            data, addr = s.recvfrom(65535)
                        except (BlockingIOError, InterruptedError):
                            break
                        except OSError:
                            break
                        self._ingest(data, addr, direction, now)
                while self._queue and self._queue[0].release_s <= now:
                    self._send(heapq.heappop(self._queue))
                self._flush_held(now)
