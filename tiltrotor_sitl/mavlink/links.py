"""MAVLink endpoints with pymavlink's URL syntax.

* ``udpout:HOST:PORT`` - send to HOST:PORT from a local port (ephemeral, or the fixed port
  PX4 SITL uses for its default links); answer every peer that talks to that local port.
* ``udpin:HOST:PORT`` (also ``udp:``) - listen on HOST:PORT; send to every peer heard from.
* ``tcpin:HOST:PORT`` - a TCP server; every accepted client gets the stream.

A link may be prefixed with a stream profile, ``PROFILE@URL`` (``gcs``, ``api``,
``minimal``; default ``gcs``), see :mod:`.streams`.

Everything binds and sends to loopback unless ``allow_remote`` is given: PX4 SITL routes
to localhost by default, and opening a vehicle to a network is an explicit choice.

Framing on the wire: UDP datagrams carry whole MAVLink frames (several per datagram, as
PX4 sends them); a datagram is split into frames by :class:`FrameSplitter`, which
resynchronises on garbage, so a datagram of random bytes costs nothing but a counter.
TCP is a byte stream; its splitter keeps the incomplete tail.
"""

from __future__ import annotations

import errno
import ipaddress
import socket
from dataclasses import dataclass

from ..errors import CliError

PROFILES = ("gcs", "api", "minimal")
#: a UDP datagram of telemetry is flushed once it would exceed this (Ethernet-safe)
MAX_DATAGRAM = 1400
#: UDP peers remembered per link (newest replaces the least recently heard)
MAX_PEERS = 8
#: unsent bytes a TCP client may fall behind by before it is disconnected
MAX_TCP_BACKLOG = 1 << 20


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


class Link:
    """One endpoint.  ``poll(sock)`` returns ``[(peer, bytes)]``; ``send(data)`` goes to every peer."""

    def __init__(self, spec: LinkSpec):
        self.spec = spec
        self.profile = spec.profile
        self.send_errors = 0

    @property
    def sockets(self) -> list[socket.socket]:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def poll(self, sock: socket.socket) -> list[tuple[object, bytes]]:
        raise NotImplementedError

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def has_peers(self) -> bool:
        raise NotImplementedError

    def close(self) -> None:
        for s in self.sockets:
            try:
                s.close()
            except OSError:
                pass


def _bind_error(spec: LinkSpec, host: str, port: int, exc: OSError) -> LinkError:
    if exc.errno == errno.EADDRINUSE:
        return LinkError(f"--mavlink {spec.text or spec.scheme}: {host}:{port} is already in use "
                         f"(another vehicle with the same --instance?)")
    return LinkError(f"--mavlink {spec.text or spec.scheme}: cannot bind {host}:{port}: {exc.strerror or exc}")


class UdpLink(Link):
    """udpout (a fixed destination plus whoever talks to us) and udpin (whoever talks to us)."""

    def __init__(self, spec: LinkSpec):
        super().__init__(spec)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if spec.scheme == "udpout":
            target = socket.gethostbyname(spec.host)
            self.target: tuple[str, int] | None = (target, spec.port)
            bind_host = "127.0.0.1" if _is_loopback(target) else "0.0.0.0"
            bind_port = spec.local_port
        else:
            self.target = None
            bind_host, bind_port = socket.gethostbyname(spec.host), spec.port
        try:
            self.sock.bind((bind_host, bind_port))
        except OSError as exc:
            self.sock.close()
            raise _bind_error(spec, bind_host, bind_port, exc) from None
        self.sock.setblocking(False)
        self.local = self.sock.getsockname()
        self.peers: list[tuple[str, int]] = []  # most recently heard last

    @property
    def sockets(self) -> list[socket.socket]:
        return [self.sock]

    def describe(self) -> str:
        lh, lp = self.local
        if self.target:
            return (f"{self.profile} link udpout -> {self.target[0]}:{self.target[1]} (local {lh}:{lp}; "
                    f"answers any peer)")
        return f"{self.profile} link udpin on {lh}:{lp} (sends to every peer heard from)"

    def poll(self, sock: socket.socket) -> list[tuple[object, bytes]]:
        out = []
        for _ in range(256):  # bounded, so a flood cannot starve the loop
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP errors surface here on some systems; nothing to read
                break
            if addr != self.target:
                if addr in self.peers:
                    if self.peers[-1] != addr:
                        self.peers.remove(addr)
                        self.peers.append(addr)
                else:
                    self.peers.append(addr)
                    if len(self.peers) > MAX_PEERS:
                        del self.peers[0]
            out.append((addr, data))
        return out

    def has_peers(self) -> bool:
        return self.target is not None or bool(self.peers)

    def send(self, data: bytes) -> None:
        sendto = self.sock.sendto
        if self.target is not None:
            try:
                sendto(data, self.target)
            except OSError:
                self.send_errors += 1
        for peer in self.peers:
            try:
                sendto(data, peer)
            except OSError:
                self.send_errors += 1


class TcpServerLink(Link):
    def __init__(self, spec: LinkSpec):
        super().__init__(spec)
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        host = socket.gethostbyname(spec.host)
        try:
            self.server.bind((host, spec.port))
        except OSError as exc:
            self.server.close()
            raise _bind_error(spec, host, spec.port, exc) from None
        self.server.listen(4)
        self.server.setblocking(False)
        self.local = self.server.getsockname()
        self.clients: dict[socket.socket, tuple[str, int]] = {}
        self.pending: dict[socket.socket, bytearray] = {}

    @property
    def sockets(self) -> list[socket.socket]:
        return [self.server, *self.clients]

    def describe(self) -> str:
        return f"{self.profile} link tcpin on {self.local[0]}:{self.local[1]} (streams to every client)"

    def has_peers(self) -> bool:
        return bool(self.clients)

    def _drop(self, sock: socket.socket) -> None:
        self.clients.pop(sock, None)
        self.pending.pop(sock, None)
        try:
            sock.close()
        except OSError:
            pass

    def poll(self, sock: socket.socket) -> list[tuple[object, bytes]]:
        if sock is self.server:
            try:
                conn, addr = self.server.accept()
            except OSError:
                return []
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.clients[conn] = addr
            return []
        if sock not in self.clients:
            return []
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            data = b""
        if not data:
            self._drop(sock)
            return []
        return [(sock, data)]

    def send(self, data: bytes) -> None:
        # TCP is a stream: a partial send must be completed later, or the client would see a
        # torn frame.  A client that falls MAX_TCP_BACKLOG behind is disconnected.
        for sock in list(self.clients):
            pending = self.pending.setdefault(sock, bytearray())
            pending += data
            try:
                sent = sock.send(pending)
                del pending[:sent]
            except (BlockingIOError, InterruptedError):
                pass
            except OSError:
                self._drop(sock)
                continue
            if len(pending) > MAX_TCP_BACKLOG:
                self.send_errors += 1
                self._drop(sock)

    def close(self) -> None:
        for sock in list(self.clients):
            self._drop(sock)
        super().close()


def open_link(spec: LinkSpec) -> Link:
    if spec.scheme == "tcpin":
        return TcpServerLink(spec)
    return UdpLink(spec)
