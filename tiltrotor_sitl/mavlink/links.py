"""MAVLink endpoints with pymavlink's URL syntax.

* ``udpout:HOST:PORT`` - send to HOST:PORT from a local port (ephemeral, or the fixed port
  PX4 SITL uses for its default links); also answer the peers that talk to that local port.
* ``udpin:HOST:PORT`` (also ``udp:``) - listen on HOST:PORT; send to the admitted peers.
* ``tcpin:HOST:PORT`` - a TCP server; every accepted client gets the stream.
  (:mod:`.udp_link` and :mod:`.tcp_link` implement them; this module has the URL, the
  framing, the base class and the bounds.)

A link may be prefixed with a stream profile, ``PROFILE@URL`` (``gcs``, ``api``,
``minimal``; default ``gcs``), see :mod:`.streams`.

Everything binds and sends to loopback unless ``allow_remote`` is given: PX4 SITL routes
to localhost by default, and opening a vehicle to a network is an explicit choice.

Framing on the wire: UDP datagrams carry whole MAVLink frames (several per datagram, as
PX4 sends them); a datagram is split into frames by :class:`FrameSplitter`, which
resynchronises on garbage, so a datagram of random bytes costs nothing but a counter.
TCP is a byte stream; its splitter keeps the incomplete tail.

Resource bounds (README "Resource bounds"), each a module constant:

* every socket lives in one ``selectors`` selector (epoll on Linux: no fd ceiling, unlike
  ``select()`` at fd 1024); a link registers a socket when it opens or accepts it and
  unregisters it *before* closing it, so the loop never waits on a closed socket;
* ``tcpin``: at most ``MAX_TCP_CLIENTS`` clients per link (PX4 serves one per TCP port; a GCS,
  MAVProxy and a logger fit).  A connection beyond the cap is accepted and closed at once
  (counted, one console line per ``NOTICE_EVERY_S`` at most) - unless an *unproven* client (no
  valid frame within ``PEER_EXPIRY_S``) holds a slot: the oldest such client makes room;
* every TCP client has a user-space send buffer of ``MAX_CLIENT_BUFFER`` bytes on top of the
  kernel's (fixed at ``CLIENT_SNDBUF``, no auto-tuning): sends never block, and a client that
  cannot keep up is disconnected, never the vehicle waiting for it;
* UDP peers (``udpin``, and whoever talks to a ``udpout`` link's local port) are admitted only
  by ``UdpLink.admit``, which the endpoint calls for a frame that passed its CRC - and,
  with a signing key, its signature.  A datagram from anyone else is read, counted and never
  answered: **0 bytes out per byte in from an unadmitted source**.  At most ``MAX_PEERS``
  peers; a peer expires ``PEER_EXPIRY_S`` after its last valid frame (PX4's datalink-loss time,
  COM_DL_LOSS_T = 10 s: a GCS sends HEARTBEAT at 1 Hz); while the table is full of live peers
  newcomers are refused, so nobody can evict a ground station that is talking.  Without a key
  any CRC-valid frame admits (as in PX4): such a peer is streamed to for at most
  ``PEER_EXPIRY_S`` after its last valid frame, within the link's bandwidth budget.
"""

from __future__ import annotations

import errno
import ipaddress
import selectors
import socket
import time
from dataclasses import dataclass
from typing import Callable

from ..errors import CliError

PROFILES = ("gcs", "api", "minimal")
#: a UDP datagram of telemetry is flushed once it would exceed this (Ethernet-safe)
MAX_DATAGRAM = 1400
#: UDP peers per link (admitted by a valid frame, see the module doc)
MAX_PEERS = 8
#: a peer (UDP) or a TCP client's proof of life lapses this long after its last valid frame (wall s)
PEER_EXPIRY_S = 10.0
#: TCP clients per tcpin link
MAX_TCP_CLIENTS = 4
#: unsent bytes a TCP client may fall behind by (beyond the kernel's buffer) before it is dropped
MAX_CLIENT_BUFFER = 256 * 1024
#: the kernel's send buffer per TCP client (fixed: Linux would auto-tune it up to 4 MB, which a
#: client that stopped reading would hold for as long; the kernel doubles the value it is given)
CLIENT_SNDBUF = 64 * 1024
#: connections taken from the listen queue per readable event (a storm cannot starve the loop)
ACCEPT_BATCH = 64
#: the listen queue (connections the kernel holds until the loop accepts them)
LISTEN_BACKLOG = 128
#: a console line about refused connections / peers / dropped clients at most this often (wall s)
NOTICE_EVERY_S = 5.0


class LinkError(CliError):
    """A link could not be opened (bad URL, port in use, remote address without --allow-remote)."""


@dataclass(frozen=True)
class LinkSpec:
    scheme: str  # udpout | udpin | tcpin
    host: str
    port: int
    profile: str = "gcs"
    #: local port for udpout (0 = ephemeral)
    local_port: int = 0
    #: how the user wrote it
    text: str = ""


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def parse_link(text: str, *, allow_remote: bool = False) -> LinkSpec:
    """Parse ``[PROFILE@]SCHEME:HOST:PORT``; raises LinkError with one clear line."""
    raw = text.strip()
    profile = "gcs"
    if "@" in raw:
        profile, raw = raw.split("@", 1)
        if profile not in PROFILES:
            raise LinkError(f"--mavlink {text!r}: unknown stream profile {profile!r} (use {', '.join(PROFILES)})")
    parts = raw.split(":")
    if len(parts) != 3:
        raise LinkError(f"--mavlink {text!r}: expected SCHEME:HOST:PORT, e.g. udpout:127.0.0.1:14550")
    scheme, host, port_s = parts
    scheme = {"udp": "udpin"}.get(scheme, scheme)
    if scheme not in ("udpout", "udpin", "tcpin"):
        raise LinkError(f"--mavlink {text!r}: unsupported scheme {parts[0]!r} (use udpout, udpin or tcpin)")
    try:
        port = int(port_s)
    except ValueError:
        raise LinkError(f"--mavlink {text!r}: port {port_s!r} is not a number") from None
    if not 0 < port < 65536 and not (port == 0 and scheme != "udpout"):
        raise LinkError(f"--mavlink {text!r}: port {port} is out of range 1-65535")
    if host == "":
        host = "127.0.0.1"
    if not allow_remote and not _is_loopback(host):
        raise LinkError(f"--mavlink {text!r}: {host} is not a loopback address; pass --allow-remote to open "
                        f"the vehicle to a network")
    try:
        socket.getaddrinfo(host, port, socket.AF_INET)
    except socket.gaierror as exc:
        raise LinkError(f"--mavlink {text!r}: cannot resolve {host!r}: {exc.strerror}") from None
    return LinkSpec(scheme, host, port, profile, text=text)


class FrameSplitter:
    """Split bytes into candidate MAVLink frames (v1 0xFE, v2 0xFD) by their length fields.

    The CRC is checked by the decoder; a frame that fails it makes the splitter resume one
    byte later (``resync``).  Bytes that cannot start a frame are counted as garbage."""

    def __init__(self, stream: bool):
        self.stream = stream
        self.buf = bytearray()
        self.garbage_bytes = 0

    def feed(self, data: bytes) -> list[bytes]:
        if self.stream:
            self.buf += data
            buf = self.buf
        else:
            buf = data
        out = []
        i, n = 0, len(buf)
        while i < n:
            b = buf[i]
            if b == 0xFD:
                if i + 3 > n:
                    break
                size = 12 + buf[i + 1] + (13 if buf[i + 2] & 0x01 else 0)
            elif b == 0xFE:
                if i + 2 > n:
                    break
                size = 8 + buf[i + 1]
            else:
                i += 1
                self.garbage_bytes += 1
                continue
            if i + size > n:
                break
            out.append(bytes(buf[i:i + size]))
            i += size
        if self.stream:
            del self.buf[:i]
            if len(self.buf) > 4096:  # never hold more than a few frames of a broken stream
                self.garbage_bytes += len(self.buf)
                self.buf.clear()
        else:
            self.garbage_bytes += n - i
        return out


class Notice:
    """A console line that is rate-limited: the first event prints, later ones within
    ``NOTICE_EVERY_S`` are counted and summed into the next line ("... (N more)")."""

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self.clock = clock
        self.console: Callable[[str], None] = lambda line: None
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def __call__(self, kind: str, text: str) -> None:
        now = self.clock()
        if now - self._last.get(kind, -NOTICE_EVERY_S) < NOTICE_EVERY_S:
            self._held[kind] = self._held.get(kind, 0) + 1
            return
        held = self._held.pop(kind, 0)
        self._last[kind] = now
        self.console(text + (f" ({held} more like it in the last {NOTICE_EVERY_S:g} s)" if held else ""))


class Link:
    """One endpoint.  ``attach(selector, data)`` registers its sockets (with ``data``);
    ``poll(sock)`` returns ``[(peer, bytes)]``; ``admit(peer, wall_s)`` marks a peer that sent
    a valid frame; ``send(data)`` goes to every admitted peer.  Never blocks, never raises
    on a client's behaviour."""

    def __init__(self, spec: LinkSpec):
        self.spec = spec
        self.profile = spec.profile
        self.send_errors = 0
        self.notice = Notice()
        self.selector: selectors.BaseSelector | None = None
        self._data = None

    @property
    def sockets(self) -> list[socket.socket]:
        raise NotImplementedError

    def attach(self, selector: selectors.BaseSelector, data=None) -> None:
        self.selector, self._data = selector, data
        for s in self.sockets:
            selector.register(s, selectors.EVENT_READ, data)

    def owns(self, sock) -> bool:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def poll(self, sock: socket.socket) -> list[tuple[object, bytes]]:
        raise NotImplementedError

    def admit(self, peer, wall_s: float) -> bool:
        raise NotImplementedError

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def has_peers(self) -> bool:
        raise NotImplementedError

    def stats(self) -> str:
        """The link's counters, one line (the stop line prints it)."""
        raise NotImplementedError

    def _close_socket(self, s: socket.socket) -> None:
        """Unregister (so the loop never waits on it), then close."""
        if self.selector is not None:
            try:
                self.selector.unregister(s)
            except (KeyError, ValueError):
                pass
        try:
            s.close()
        except OSError:
            pass

    def close(self) -> None:
        for s in self.sockets:
            self._close_socket(s)


def bind_nonblocking(sock, spec: LinkSpec, host: str, port: int) -> tuple[str, int]:
    """Bind ``sock`` to ``host:port`` and make it non-blocking; its local address.  A refused
    bind closes the socket and is one LinkError line (the service then exits 2)."""
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise _bind_error(spec, host, port, exc) from None
    sock.setblocking(False)
    return sock.getsockname()


def _bind_error(spec: LinkSpec, host: str, port: int, exc: OSError) -> LinkError:
    if exc.errno == errno.EADDRINUSE:
        return LinkError(f"--mavlink {spec.text or spec.scheme}: {host}:{port} is already in use "
                         f"(another vehicle with the same --instance?)")
    return LinkError(f"--mavlink {spec.text or spec.scheme}: cannot bind {host}:{port}: {exc.strerror or exc}")
