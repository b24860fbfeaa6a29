"""UDP links (``udpout`` and ``udpin``): datagrams of whole frames, peers admitted only by a
valid frame (see :mod:`.links` for the bounds and the amplification statement)."""

from __future__ import annotations

import socket
import time

from .links import MAX_PEERS, PEER_EXPIRY_S, Link, LinkSpec, _is_loopback, bind_nonblocking


class UdpLink(Link):
    """udpout (a fixed destination plus admitted peers) and udpin (admitted peers only)."""

    def __init__(self, spec: LinkSpec, *, max_peers: int = MAX_PEERS, peer_expiry_s: float = PEER_EXPIRY_S):
        super().__init__(spec)
        self.max_peers = max_peers
        self.peer_expiry_s = peer_expiry_s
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
        self.local = bind_nonblocking(self.sock, spec, bind_host, bind_port)
        #: admitted peer -> wall time (monotonic s) of its last valid frame
        self.peers: dict[tuple[str, int], float] = {}
        self.peers_admitted = 0
        self.peers_refused = 0
        self.peers_expired = 0
        self.datagrams_in = 0
        self._next_expiry = 0.0

    @property
    def sockets(self) -> list[socket.socket]:
        return [self.sock]

    def owns(self, sock) -> bool:
        return sock is self.sock

    def describe(self) -> str:
        lh, lp = self.local
        if self.target:
            return (f"{self.profile} link udpout -> {self.target[0]}:{self.target[1]} (local {lh}:{lp}; "
                    f"answers up to {self.max_peers} peers that send a valid frame)")
        return (f"{self.profile} link udpin on {lh}:{lp} (sends to up to {self.max_peers} peers that sent a valid "
                f"frame in the last {self.peer_expiry_s:g} s)")

    def poll(self, sock: socket.socket) -> list[tuple[object, bytes]]:
        out = []
        for _ in range(256):  # bounded, so a flood cannot starve the loop
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP errors surface here on some systems; nothing to read
                break
            out.append((addr, data))
        self.datagrams_in += len(out)
        return out

    def admit(self, peer, wall_s: float) -> bool:
        """``peer`` sent a frame that passed CRC (and signing): it gets the link's stream."""
        if peer == self.target:
            return True
        peers = self.peers
        if peer in peers:
            peers[peer] = wall_s
            return True
        self._expire(wall_s, force=True)
        if len(peers) >= self.max_peers:  # full of live peers: a newcomer never evicts one
            self.peers_refused += 1
            self.notice("peer-refused", f"MAVLink {self.spec.text or self.spec.scheme}: peer {peer[0]}:{peer[1]} "
                                        f"refused: {self.max_peers} peers are live (a peer expires "
                                        f"{self.peer_expiry_s:g} s after its last valid frame)")
            return False
        peers[peer] = wall_s
        self.peers_admitted += 1
        return True

    def _expire(self, now: float, force: bool = False) -> None:
        if not self.peers or (not force and now < self._next_expiry):
            return
        self._next_expiry = now + 0.25
        limit = now - self.peer_expiry_s
        for p in [p for p, t in self.peers.items() if t < limit]:
            del self.peers[p]
            self.peers_expired += 1

    def stats(self) -> str:
        return (f"{self.datagrams_in} datagrams in; peers {self.peers_admitted} admitted, {self.peers_refused} "
                f"refused (table full), {self.peers_expired} expired; {self.send_errors} send errors")

    def has_peers(self) -> bool:
        if self.target is not None:
            return True
        self._expire(time.monotonic())
        return bool(self.peers)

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
