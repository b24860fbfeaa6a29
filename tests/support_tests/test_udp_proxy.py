"""The test proxy itself, with plain UDP sockets on 127.0.0.1 (no service involved)."""

from __future__ import annotations

import socket
import struct
import time

import pytest

from support.udp_proxy import TO_CLIENT, TO_SERVICE, Impairment, UdpProxy


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    return s


def _recv_all(s: socket.socket, quiet_s: float = 0.3) -> list[bytes]:
    """Everything that arrives until the socket has been quiet for ``quiet_s``."""
    out = []
    s.settimeout(quiet_s)
    while True:
        try:
            out.append(s.recv(65535))
        except socket.timeout:
            return out


def _seqs(datagrams: list[bytes]) -> list[int]:
    return [struct.unpack("<I", d[:4])[0] for d in datagrams]


def _pkt(i: int) -> bytes:
    return struct.pack("<I", i) + b"x" * 20


def _send_paced(s: socket.socket, port: int, n: int, every: int = 50) -> None:
    for i in range(n):
        s.sendto(_pkt(i), ("127.0.0.1", port))
        if i % every == every - 1:
            time.sleep(0.002)  # keep loopback buffers from overflowing: we test the proxy, not the kernel


@pytest.fixture
def pair():
    client, service = _sock(), _sock()
    yield client, service
    client.close()
    service.close()


def test_passthrough_both_directions_in_order(pair):
    client, service = pair
    with UdpProxy(service_addr=service.getsockname()) as proxy:
        _send_paced(client, proxy.client_port, 300)
        got = _recv_all(service)
        assert _seqs(got) == list(range(300))
        # the service answers whoever talked to it: the proxy learned the client's address
        _send_paced(service, proxy.service_port, 300)
        back = _recv_all(client)
        assert _seqs(back) == list(range(300))
        st = proxy.stats()
    for d in (TO_SERVICE, TO_CLIENT):
        assert st[d].received == 300 and st[d].forwarded == 300
        assert st[d].dropped == st[d].duplicated == st[d].reordered == 0


def test_learns_the_service_address_from_its_first_datagram(pair):
    """The service's udpout link sends first, to the proxy's service port."""
    client, service = pair
    with UdpProxy(client_addr=client.getsockname()) as proxy:
        service.sendto(_pkt(7), ("127.0.0.1", proxy.service_port))
        assert _seqs(_recv_all(client)) == [7]
        client.sendto(_pkt(8), ("127.0.0.1", proxy.client_port))
        assert _seqs(_recv_all(service)) == [8]


def _lossy_run(seed: int, loss: float, n: int = 1000) -> tuple[list[int], dict]:
    client, service = _sock(), _sock()
    try:
        with UdpProxy(service_addr=service.getsockname(), seed=seed,
                      to_service=Impairment(loss=loss)) as proxy:
            _send_paced(client, proxy.client_port, n)
            got = _seqs(_recv_all(service))
            return got, proxy.stats()
    finally:
        client.close()
        service.close()


def test_seeded_loss_is_counted_and_reproducible():
    got, st = _lossy_run(seed=42, loss=0.3)
    c = st[TO_SERVICE]
    assert c.received == 1000
    assert c.dropped + c.forwarded == 1000
    assert len(got) == c.forwarded
    assert got == sorted(got)  # loss alone never reorders
    assert 0.25 < c.dropped / 1000 < 0.35
    again, _ = _lossy_run(seed=42, loss=0.3)
    assert again == got  # same seed, same datagrams lost
    other, _ = _lossy_run(seed=43, loss=0.3)
    assert other != got


def test_duplication_sends_every_chosen_datagram_twice(pair):
    client, service = pair
    with UdpProxy(service_addr=service.getsockname(), to_service=Impairment(duplicate=1.0)) as proxy:
        _send_paced(client, proxy.client_port, 200)
        got = _seqs(_recv_all(service))
        st = proxy.stats()[TO_SERVICE]
    assert sorted(got) == sorted(list(range(200)) * 2)
    assert st.duplicated == 200 and st.forwarded == 400


def test_reordering_delivers_everything_out_of_order(pair):
    client, service = pair
    with UdpProxy(service_addr=service.getsockname(), seed=3, to_service=Impairment(reorder=0.3)) as proxy:
        _send_paced(client, proxy.client_port, 500)
        got = _seqs(_recv_all(service))
        st = proxy.stats()[TO_SERVICE]
    assert sorted(got) == list(range(500))  # nothing lost
    inversions = sum(1 for a, b in zip(got, got[1:]) if b < a)
    assert st.reordered > 50
    # each held datagram lands right after its successor (unless none came within 50 ms)
    assert 0.9 * st.reordered <= inversions <= st.reordered


def test_delay_holds_datagrams_back(pair):
    client, service = pair
    with UdpProxy(service_addr=service.getsockname(), to_service=Impairment(delay_s=0.15)) as proxy:
        t0 = time.monotonic()
        client.sendto(_pkt(1), ("127.0.0.1", proxy.client_port))
        service.settimeout(2.0)
        service.recv(100)
        elapsed = time.monotonic() - t0
        assert proxy.stats()[TO_SERVICE].delayed == 1
    assert elapsed >= 0.15


def test_cut_and_restore_a_link_while_running(pair):
    client, service = pair
    with UdpProxy(service_addr=service.getsockname()) as proxy:
        proxy.set(TO_SERVICE, loss=1.0)
        _send_paced(client, proxy.client_port, 50)
        assert _recv_all(service, 0.2) == []
        proxy.set(TO_SERVICE, loss=0.0)
        _send_paced(client, proxy.client_port, 50)
        assert _seqs(_recv_all(service)) == list(range(50))
        st = proxy.stats()[TO_SERVICE]
    assert st.dropped == 50 and st.forwarded == 50


def test_bad_impairments_are_refused():
    with pytest.raises(ValueError, match="loss"):
        Impairment(loss=1.5)
    with pytest.raises(ValueError, match="delays"):
        Impairment(delay_s=-1)
    proxy = UdpProxy()
    try:
        with pytest.raises(ValueError, match="direction"):
            proxy.set("sideways", loss=0.1)
    finally:
        proxy.close()
