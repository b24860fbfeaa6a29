"""Issue 11, class 2: no datagram evicts a ground station from a udpin link (the real service).

Found: peers were admitted before the CRC and signature checks, only 8 kept, none expired: one
byte every 100 ms from 9 ports cut a keyed GCS from 350 to 35 msg/s, and eight one-byte
datagrams made the service stream ~19 kB/s to each port for the rest of the run (96,000x).

Now (mavlink/links.py): a peer is admitted by a frame that passed its CRC and, with a key, its
signature; it expires PEER_EXPIRY_S (10 s) after its last valid frame; while the table is full
of live peers newcomers are refused.  The amplification bound, tested here for every attacker:
**0 bytes out per byte in from an unadmitted source**; an admitted peer (no key: any CRC-valid
frame) is streamed to for at most PEER_EXPIRY_S after its last valid frame.

The campaign: one-byte datagrams, random junk, CRC-valid unsigned frames, frames signed with a
wrong key, from 9, 32 and 100 ports, interleaved with a keyed GCS's traffic, before and after
the GCS arrives; without a key, junk from 9 ports, a table filled by 12 talking peers, and
their expiry.  The legitimate GCS's LOCAL_POSITION_NED keeps its 50 Hz in vehicle time.
"""

from __future__ import annotations

import random
import secrets
import socket
import time

import pytest
from hypothesis import given, settings, strategies as st

from support.service import ServiceProc
from support.hostile import M, RawMav, UdpGcs, stop_stats
from support.net import free_port

SPEEDUP = 5
LPN_HZ = 50
KEY = secrets.token_bytes(32)
WRONG = secrets.token_bytes(32)
REPORT: list[str] = []


def _service(tmp, key: bytes | None):
    port = free_port(socket.SOCK_DGRAM)
    args = ["--mavlink", f"minimal@udpin:127.0.0.1:{port}"]
    if key is not None:
        kf = tmp / "vehicle.key"
        kf.write_text(key.hex() + "\n")
        args += ["--signing-key-file", str(kf)]
    svc = ServiceProc(tmp, *args, speedup=SPEEDUP, profile="minimal")
    svc.up()  # up (the observer on the udpout link)
    svc.addr = ("127.0.0.1", port)
    return svc


def _join(svc, key: bytes | None) -> UdpGcs:
    """The legitimate GCS: talks first (signed when keyed), asks for LOCAL_POSITION_NED at 50 Hz."""
    gcs = UdpGcs(svc.addr, key=key)
    end = time.time() + 20
    while not gcs.stamps and time.time() < end:
        gcs.pump()
        gcs.request(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, LPN_HZ)
        time.sleep(0.2)
        gcs.pump()
    assert gcs.stamps, "the GCS was never served"
    return gcs


def _run(gcs: UdpGcs, wall_s: float, attack=None) -> float:
    """Keep the GCS talking (and the attack going) for ``wall_s``; the GCS's rate in vehicle time."""
    gcs.pump()
    i0 = len(gcs.stamps)
    end = time.time() + wall_s
    while time.time() < end:
        if attack is not None:
            attack()
        gcs.pump()
        time.sleep(0.005)
    return gcs.rate_since(i0)


def _garbage(rng: random.Random, raw: RawMav, kind: str) -> None:
    m = raw.mav
    if kind == "byte":
        raw.raw(bytes([rng.randrange(256)]))
    elif kind == "junk":
        raw.raw(rng.randbytes(rng.randrange(1, 300)))
    elif kind == "bad-crc":
        f = bytearray(m.heartbeat_encode(M.MAV_TYPE_GCS, 0, 0, 0, 0).pack(m))
        f[-1] ^= 0xFF
        raw.raw(bytes(f))
    elif kind == "unsigned-valid":  # passes CRC; HEARTBEAT even passes the signing policy unsigned
        raw.send(rng.choice([m.heartbeat_encode(M.MAV_TYPE_GCS, 0, 0, 0, 0),
                             m.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 1000, 0, 0, 0, 0, 0),
                             m.param_request_list_encode(1, 1)]))
    elif kind == "wrong-key":
        raw.send(m.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                       0, 0, 0, 0, 0, 0))


KINDS = ("byte", "junk", "bad-crc", "unsigned-valid", "wrong-key")


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    svc = _service(tmp_path_factory.mktemp("peers-keyed"), KEY)
    yield svc
    svc.close()
    assert "Traceback" not in svc.log()
    REPORT.append(f"  keyed link stop line: {stop_stats(svc.log(), 'udpin')}")


def _fly_under_attack(svc, gcs, attackers, attack, report: str) -> None:
    """The GCS flies 4 s of vehicle time while ``attack`` runs: it keeps its full stream rate,
    and the attackers get nothing back.  ``report`` is formatted with rate, out and back."""
    rate = _run(gcs, 4.0, attack)
    time.sleep(0.3)
    out = sum(a.bytes_out for a in attackers)
    back = sum(a.drain() for a in attackers)
    REPORT.append(report.format(rate=rate, out=out, back=back))
    assert abs(rate - LPN_HZ) < 0.1 * LPN_HZ, rate
    assert back == 0 and svc.alive()


def _close(gcs, attackers) -> None:
    if gcs is not None:
        gcs.close()
    for a in attackers:
        a.close()


def test_found_attack_one_byte_every_100ms_from_9_ports(keyed):
    gcs = _join(keyed, KEY)
    attackers = [RawMav(keyed.addr) for _ in range(9)]
    next_at = [0.0]

    def attack():
        if time.time() >= next_at[0]:
            next_at[0] = time.time() + 0.1
            for a in attackers:
                a.raw(b"\x00")

    try:
        _fly_under_attack(keyed, gcs, attackers, attack, "  found attack (9 ports x 1 byte / 100 ms): GCS {rate:.1f} Hz "
                          "vehicle time; attackers sent {out} bytes, got {back} (amplification 0)")
    finally:
        _close(gcs, attackers)


@pytest.mark.parametrize("ports, before", [(9, False), (32, True), (100, False)])
def test_mixed_garbage_from_many_ports_never_admits_and_never_evicts(keyed, ports, before):
    rng = random.Random(ports)
    attackers = [RawMav(keyed.addr, key=WRONG if i % 5 == 4 else None, sysid=1 + i % 250) for i in range(ports)]

    def attack():
        for _ in range(rng.randrange(1, 8)):
            a = rng.choice(attackers)
            _garbage(rng, a, rng.choice(KINDS) if a.mav.signing.secret_key is None else "wrong-key")

    gcs = None
    try:
        if before:  # the attackers fill the table first (if they could): the GCS must still get in
            end = time.time() + 2.0
            while time.time() < end:
                attack()
                time.sleep(0.002)
        gcs = _join(keyed, KEY)
        _fly_under_attack(keyed, gcs, attackers, attack, f"  {ports} ports of mixed garbage ("
                          f"{'before and ' if before else ''}during the GCS): GCS {{rate:.1f}} Hz vehicle time; "
                          "attackers sent {out} bytes, got {back}")
    finally:
        _close(gcs, attackers)


def test_without_a_key_junk_is_never_answered_and_live_peers_are_never_evicted(tmp_path):
    svc = _service(tmp_path, None)
    rng = random.Random(2)
    gcs = _join(svc, None)
    junk = [RawMav(svc.addr) for _ in range(9)]
    talkers = [UdpGcs(svc.addr, sysid=100 + i) for i in range(12)]
    try:
        # 1. junk (no frame passes its CRC) from 9 ports: never answered
        rate = _run(gcs, 2.0, lambda: _garbage(rng, rng.choice(junk), rng.choice(("byte", "junk", "bad-crc"))))
        assert rate > 0.9 * LPN_HZ and sum(j.drain() for j in junk) == 0
        # 2. 12 peers that talk (valid frames): 7 slots left next to the GCS, 5 refused
        rate = _run(gcs, 3.0, lambda: [t.pump() for t in talkers])
        served_talkers = [t for t in talkers if t.bytes_in > 0]
        REPORT.append(f"  no key: 12 talking peers next to a GCS: {len(served_talkers)} admitted, GCS {rate:.1f} Hz")
        assert len(served_talkers) == 7 and abs(rate - LPN_HZ) < 0.1 * LPN_HZ
        # 3. they go silent: after PEER_EXPIRY_S (10 s wall) they get nothing more; the GCS stays
        _run(gcs, 11.0)
        for t in talkers:
            t.drain()
        rate = _run(gcs, 2.0)
        late = sum(t.drain() for t in talkers)
        REPORT.append(f"  ... silent for 11 s: they got {late} bytes more (expired); GCS {rate:.1f} Hz")
        assert late == 0 and abs(rate - LPN_HZ) < 0.1 * LPN_HZ
        # 4. a newcomer now gets a slot
        newcomer = UdpGcs(svc.addr, sysid=99)
        _run(gcs, 1.5, newcomer.pump)
        assert newcomer.bytes_in > 0
        newcomer.close()
    finally:
        gcs.close()
        for s in junk + talkers:
            s.close()
        svc.close()
    st = stop_stats(svc.log(), "udpin")
    REPORT.append(f"  no-key link stop line: {st}")
    assert st["admitted"] == 1 + 7 + 1 and st["expired"] >= 7 and st["refused"] >= 5
    assert "Traceback" not in svc.log()


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 19), st.floats(0.0, 3.0)), max_size=200))
def test_the_peer_table_never_evicts_a_live_peer(events):
    """Any order of valid frames from 20 senders, any spacing (the real UdpLink, wall times
    handed in): at most MAX_PEERS; a peer heard within PEER_EXPIRY_S is never dropped; a
    newcomer is refused exactly when every slot holds a live peer."""
    from tiltrotor_sitl.mavlink.links import MAX_PEERS, PEER_EXPIRY_S, LinkSpec
    from tiltrotor_sitl.mavlink.udp_link import UdpLink

    link = UdpLink(LinkSpec("udpin", "127.0.0.1", 0, "minimal"))
    try:
        heard: dict[int, float] = {}  # sender -> its last admitted frame
        now = 1000.0
        for who, dt in events:
            now += dt
            addr = ("127.0.0.1", 20000 + who)
            live = {p for p, t in heard.items() if now - t <= PEER_EXPIRY_S}
            was_in = addr in link.peers
            ok = link.admit(addr, now)
            assert ok == (was_in or who in live or len(live) < MAX_PEERS)
            if ok:
                heard[who] = now
            assert len(link.peers) <= MAX_PEERS
            assert all(("127.0.0.1", 20000 + p) in link.peers for p in live)  # never evicted
    finally:
        link.close()


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "udpin peers (README Hardening report, class 2):", *REPORT]))
