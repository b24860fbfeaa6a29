"""The ``tcpin`` link: a TCP server with a client cap, non-blocking sends and a bounded
per-client send buffer (see :mod:`.links` for the bounds)."""

from __future__ import annotations

import selectors
import socket
import time

from .links import (ACCEPT_BATCH, CLIENT_SNDBUF, LISTEN_BACKLOG, MAX_CLIENT_BUFFER, MAX_TCP_CLIENTS, PEER_EXPIRY_S,
                    Link, LinkSpec, bind_nonblocking)


class TcpClient:
    __slots__ = ("sock", "addr", "out", "connected_s", "valid_s")

    def __init__(self, sock: socket.socket, addr, now: float):
        self.sock = sock
        self.addr = addr
        self.out = bytearray()  # what the kernel did not take yet
        self.connected_s = now
        self.valid_s = -1e18  # wall time of its last valid frame

    def proven(self, now: float, expiry_s: float) -> bool:
        return now - self.valid_s <= expiry_s


class TcpServerLink(Link):
    def __init__(self, spec: LinkSpec, *, max_clients: int = MAX_TCP_CLIENTS,
                 max_buffer: int = MAX_CLIENT_BUFFER, peer_expiry_s: float = PEER_EXPIRY_S):
        super().__init__(spec)
        self.max_clients = max_clients
        self.max_buffer = max_buffer
        self.peer_expiry_s = peer_expiry_s
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        host = socket.gethostbyname(spec.host)
        self.local = bind_nonblocking(self.server, spec, host, spec.port)
        self.server.listen(LISTEN_BACKLOG)
        self.clients: dict[socket.socket, TcpClient] = {}
        self.accepted = 0
        self.refused = 0
        self.evicted = 0
        self.dropped_slow = 0
        self.dropped_error = 0
        self.accept_errors = 0

    @property
    def sockets(self) -> list[socket.socket]:
        return [self.server, *self.clients]

    def owns(self, sock) -> bool:
        return sock is self.server or sock in self.clients

    def describe(self) -> str:
        return (f"{self.profile} link tcpin on {self.local[0]}:{self.local[1]} (streams to up to "
                f"{self.max_clients} clients)")

    def has_peers(self) -> bool:
        return bool(self.clients)

    def stats(self) -> str:
        return (f"clients {self.accepted} accepted, {self.refused} refused (cap {self.max_clients}), {self.evicted} "
                f"evicted (silent), {self.dropped_slow} dropped (not reading), {self.dropped_error} dropped (send "
                f"error); {self.accept_errors} accept errors")

    def _drop(self, sock: socket.socket, why: str) -> None:
        c = self.clients.pop(sock, None)
        self._close_socket(sock)
        if c is not None:
            self.notice(f"drop-{why}", f"MAVLink {self.spec.text or 'tcpin'}: client {c.addr[0]}:{c.addr[1]} "
                                       f"disconnected: {why}")

    def _accept(self) -> None:
        now = time.monotonic()
        for _ in range(ACCEPT_BATCH):
            try:
                conn, addr = self.server.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # EMFILE, ECONNABORTED ...: leave it for the next event
                self.accept_errors += 1
                return
            if len(self.clients) >= self.max_clients and not self._evict_unproven(now):
                self.refused += 1
                try:
                    conn.close()  # accepted and closed at once: the client sees an orderly end
                except OSError:
                    pass
                self.notice("refused", f"MAVLink {self.spec.text or 'tcpin'}: connection from {addr[0]}:{addr[1]} "
                                       f"refused: {self.max_clients} clients are connected (refused so far: "
                                       f"{self.refused})")
                continue
            self.accepted += 1
            conn.setblocking(False)
            try:
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, CLIENT_SNDBUF)
            except OSError:  # already reset by the peer
                self.dropped_error += 1
                conn.close()
                continue
            self.clients[conn] = TcpClient(conn, addr, now)
            if self.selector is not None:
                self.selector.register(conn, selectors.EVENT_READ, self._data)

    def _evict_unproven(self, now: float) -> bool:
        """Make room by dropping the oldest client without a valid frame within the expiry."""
        idle = [c for c in self.clients.values() if not c.proven(now, self.peer_expiry_s)]
        if not idle:
            return False
        oldest = min(idle, key=lambda c: c.connected_s)
        self.evicted += 1
        self._drop(oldest.sock, f"no valid frame for {self.peer_expiry_s:g} s and another client was waiting")
        return True

    def poll(self, sock: socket.socket) -> list[tuple[object, bytes]]:
        if sock is self.server:
            self._accept()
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
            self._drop(sock, "closed by the client")
            return []
        return [(sock, data)]

    def admit(self, peer, wall_s: float) -> bool:
        c = self.clients.get(peer)
        if c is None:
            return False
        c.valid_s = wall_s
        return True

    def send(self, data: bytes) -> None:
        # TCP is a stream: what the kernel does not take now is kept (in order) and sent first
        # next time, or the client would see a torn frame.  A client more than max_buffer
        # behind is dropped: it is not reading, and the vehicle never waits for it.
        for sock, c in list(self.clients.items()):
            out = c.out
            try:
                if out:
                    out += data
                    sent = sock.send(out)
                    del out[:sent]
                else:
                    sent = sock.send(data)
                    if sent < len(data):
                        out += memoryview(data)[sent:]
            except (BlockingIOError, InterruptedError):
                if not out:
                    out += data
            except OSError as exc:  # reset, broken pipe: the client is gone
                self.dropped_error += 1
                self._drop(sock, f"send failed ({exc.strerror or exc})")
                continue
            if len(out) > self.max_buffer:
                self.send_errors += 1
                self.dropped_slow += 1
                self._drop(sock, f"more than {self.max_buffer} bytes behind (not reading)")

    def close(self) -> None:
        for sock in list(self.clients):
            self.clients.pop(sock, None)
            self._close_socket(sock)
        self._close_socket(self.server)
