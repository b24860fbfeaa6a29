"""Issue 11, class 3: one validly signed frame must not poison the signing clock.

The found attack: a key holder whose clock is a year ahead, or a frame stamped 2^48-1, moved
the vehicle's signing timestamp without bound; after that every new ground station was "more
than a minute behind" (locked out) and everything the vehicle sent looked like a replay.

* the policy alone (hypothesis over random orderings of far-future, far-past, near-2^48 and
  sane timestamps, several ground stations and link ids): no accepted timestamp is beyond the
  wall clock + MAX_AHEAD_TICKS, the local clock never is either, every stream's accepted
  timestamps strictly increase, outgoing timestamps strictly increase, and a ground station
  with a sane clock is always accepted afterwards;
* the real service over UDP on 127.0.0.1 with keyed pymavlink encoders: the found attack,
  then a campaign whose every frame's fate (answered or not) matches the policy's verdict;
  the vehicle's own timestamps stay near the wall clock and strictly increase;
* SETUP_SIGNING with no key set is refused (one STATUSTEXT line) unless
  ``--allow-setup-signing``.
"""

from __future__ import annotations

import re
import secrets
import socket
import time

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from support.service import ServiceProc, keyed_service
from tiltrotor_sitl.mavlink import signing
from tiltrotor_sitl.mavlink.signing import MAX_AHEAD_TICKS, MAX_TIMESTAMP, TICKS_PER_S, SigningPolicy, Verdict

M = mavutil.mavlink
KEY = secrets.token_bytes(32)
NOW_S = 1_760_000_000.0
YEAR_TICKS = 365 * 86400 * TICKS_PER_S
REPORT: list[str] = []

#: timestamps a key holder may send, relative to the wall clock; each >= 30 s from a boundary
#: (the 60 s margin ahead, the 60 s new-stream window behind), so wall-clock jitter between this
#: process and the service cannot change a verdict
OFFSETS_S = {"now": 0, "+30 s": 30, "-30 s": -30, "+120 s": 120, "-120 s": -120, "-1 h": -3600,
             "+1 year": 365 * 86400}
ABSOLUTE = {"2^48-1": MAX_TIMESTAMP, "2^48-2": MAX_TIMESTAMP - 1, "near 0 (wrapped)": 5}


def _ts(kind: str, wall_ticks: int) -> int:
    if kind in ABSOLUTE:
        return ABSOLUTE[kind]
    return max(0, min(MAX_TIMESTAMP, wall_ticks + OFFSETS_S[kind] * TICKS_PER_S))


def _frame(sysid: int, link_id: int, ts: int, msg=None, compid: int = 190, key: bytes = KEY) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = ts
    msg = msg if msg is not None else mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0,
                                                              0, 0)
    return msg.pack(mav)


# ================================================================== the policy alone
def _policy() -> SigningPolicy:
    p = SigningPolicy(KEY)
    p.advance_clock(NOW_S)
    return p


def test_the_found_attack_on_the_policy():
    for poison in (MAX_TIMESTAMP, signing.timestamp_from_unix(NOW_S) + YEAR_TICKS):
        p = _policy()
        before = p.timestamp
        assert p.verify(_frame(250, 1, poison)) is Verdict.DROPPED_FUTURE
        assert p.timestamp == before and p.streams == {} and p.counters.dropped_future == 1
        # the same key holder with its clock fixed, and a new ground station, both get in
        assert p.verify(_frame(250, 1, before)) is Verdict.SIGNED
        assert p.verify(_frame(251, 0, before - 10 * TICKS_PER_S)) is Verdict.SIGNED


def test_the_local_clock_leads_the_wall_clock_by_at_most_the_margin_and_others_still_connect():
    p = _policy()
    wall = p.wall_timestamp
    assert p.verify(_frame(250, 1, wall + MAX_AHEAD_TICKS)) is Verdict.SIGNED  # exactly the margin: accepted
    assert p.verify(_frame(250, 1, wall + MAX_AHEAD_TICKS + 1)) is Verdict.DROPPED_FUTURE
    assert p.timestamp == wall + MAX_AHEAD_TICKS
    # a ground station 50 s slow is a new stream judged against the wall clock, not the
    # local clock that a fast key holder pushed ahead
    assert p.verify(_frame(251, 0, wall - 50 * TICKS_PER_S)) is Verdict.SIGNED
    assert p.verify(_frame(252, 0, wall - 61 * TICKS_PER_S)) is Verdict.DROPPED_REPLAY  # the spec's minute
    # SETUP_SIGNING's initial timestamp is bounded the same way
    q = SigningPolicy(None, timestamp=wall, allow_setup_without_key=True)
    assert q.setup_signing(list(KEY), MAX_TIMESTAMP, armed=False).accepted
    assert q.timestamp == wall + MAX_AHEAD_TICKS


EVENT = st.tuples(st.integers(0, 2),                                  # which ground station (sysid 250 + n)
                  st.integers(0, 1),                                  # its link id
                  st.sampled_from(sorted(OFFSETS_S) + sorted(ABSOLUTE)),  # its timestamp
                  st.integers(0, 90))                                 # wall seconds that pass first


@settings(max_examples=300, deadline=None)
@given(st.lists(EVENT, min_size=1, max_size=40), st.integers(0, 20))
def test_random_orderings_keep_every_bound(events, sent_between):
    p = _policy()
    wall_s = NOW_S
    last_out = 0
    accepted: dict[tuple, int] = {}
    for gcs, link_id, kind, dt in events:
        wall_s += dt
        p.advance_clock(wall_s)
        wall = signing.timestamp_from_unix(wall_s)
        ts = _ts(kind, wall)
        verdict = p.verify(_frame(250 + gcs, link_id, ts))
        stream = (250 + gcs, 190, link_id)
        if verdict is Verdict.SIGNED:
            assert ts <= wall + MAX_AHEAD_TICKS
            assert ts > accepted.get(stream, -1)  # each stream strictly increases
            accepted[stream] = ts
        elif ts > wall + MAX_AHEAD_TICKS:
            assert verdict is Verdict.DROPPED_FUTURE
        assert p.timestamp <= max(p.wall_timestamp + MAX_AHEAD_TICKS, last_out)
        # the vehicle keeps sending in between: its timestamps strictly increase
        hb = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        for _ in range(sent_between):
            frame = bytearray(hb.heartbeat_encode(2, 12, 0, 0, 4).pack(hb))
            frame[2] |= signing.INCOMPAT_FLAG_SIGNED
            out = int.from_bytes(p.trailer(bytes(frame))[1:7], "little")
            assert out > last_out
            last_out = out
    # recovery: whatever came before, a ground station with a sane clock gets in
    assert p.verify(_frame(249, 3, signing.timestamp_from_unix(wall_s))) is Verdict.SIGNED
    c = p.counters
    assert c.accepted_signed + c.dropped == len(events) + 1


# ================================================================== the real service
class Gcs:
    """Ground stations on one UDP socket: keyed encoders with chosen timestamps."""

    def __init__(self, addr):
        self.addr = addr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dec = mavlink2.MAVLink(None)
        self.dec.robust_parsing = True
        self.vehicle_ts: list[int] = []

    def send(self, sysid: int, link_id: int, ts: int, index: int, compid: int = 190) -> None:
        mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.sock.sendto(_frame(sysid, link_id, ts, mav.param_request_read_encode(1, 1, b"", index), compid),
                         self.addr)

    def answers(self, until_index: int, timeout_s: float = 30.0) -> set[int]:
        """Parameter indices answered, until ``until_index`` is (a bounded wait)."""
        self.sock.settimeout(0.2)
        got: set[int] = set()
        end = time.time() + timeout_s
        while until_index not in got and time.time() < end:
            try:
                data = self.sock.recv(65535)
            except socket.timeout:
                continue
            for m in self.dec.parse_buffer(data) or []:
                if m.get_type() == "PARAM_VALUE":
                    got.add(m.param_index)
                buf = bytes(m.get_msgbuf())
                if buf[0] == 0xFD and buf[2] & signing.INCOMPAT_FLAG_SIGNED:  # the vehicle's signing timestamp
                    self.vehicle_ts.append(int.from_bytes(buf[-12:-6], "little"))
        assert until_index in got, f"no answer to the sentinel (index {until_index}) in {timeout_s} s"
        return got

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    svc = keyed_service(tmp_path_factory.mktemp("clock"), KEY, speedup=10)
    svc.gcs = Gcs(svc.addr)
    svc.model = SigningPolicy(KEY, timestamp=signing.timestamp_from_unix(time.time()))
    svc.n_future = 0
    yield svc
    svc.gcs.close()
    svc.close()
    print("\n".join(["", "signing clock:", *REPORT]))


def _sane() -> int:
    return signing.timestamp_from_unix(time.time())


def test_the_found_attack_against_the_service(keyed):
    g = keyed.gcs
    for i, poison in enumerate((MAX_TIMESTAMP, _sane() + YEAR_TICKS)):
        g.send(200 + i, 1, poison, index=i)  # a key holder's far-future frame: refused
        keyed.n_future += 1
        g.send(210 + i, 0, _sane(), index=10 + i)  # a new GCS with a sane clock, right after it
        got = g.answers(10 + i)
        assert i not in got
    # the vehicle's own timestamps stayed near the wall clock (not dragged to 2^48-1)
    assert g.vehicle_ts and max(g.vehicle_ts) <= _sane() + MAX_AHEAD_TICKS
    assert g.vehicle_ts == sorted(set(g.vehicle_ts))  # strictly increasing, as received
    REPORT.append(f"  found attack: 2^48-1 and +1 year refused; a new GCS answered right after; "
                  f"{len(g.vehicle_ts)} vehicle frames, timestamps strictly increasing, max "
                  f"{(max(g.vehicle_ts) - _sane()) / TICKS_PER_S:+.1f} s from the wall clock")


CAMPAIGN_EVENT = st.tuples(st.integers(0, 2), st.integers(0, 1), st.sampled_from(sorted(OFFSETS_S) + sorted(ABSOLUTE)))
_campaign = {"examples": 0, "frames": 0, "answered": 0, "future": 0}
_sysid_block = iter(range(2, 200, 4))  # fresh ground stations per example (streams outlive an example)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
          phases=[Phase.explicit, Phase.reuse, Phase.generate])  # no shrinking: each example costs wall time
@given(events=st.lists(CAMPAIGN_EVENT, min_size=1, max_size=8))
def test_campaign_every_frame_fares_as_the_policy_says(keyed, events):
    g, model = keyed.gcs, keyed.model
    base = next(_sysid_block)
    expect: set[int] = set()
    index0 = 0  # parameter indices tell the frames apart (the sentinel's answer comes after all of theirs)
    for k, (gcs, link_id, kind) in enumerate(events):
        now = time.time()
        model.advance_clock(now)
        ts = _ts(kind, signing.timestamp_from_unix(now))
        sysid = base + gcs
        verdict = model.verify(_frame(sysid, link_id, ts))
        if verdict is Verdict.SIGNED:
            expect.add(index0 + k)
        _campaign["future"] += verdict is Verdict.DROPPED_FUTURE
        keyed.n_future += verdict is Verdict.DROPPED_FUTURE
        g.send(sysid, link_id, ts, index0 + k)
    sentinel = index0 + len(events)
    g.send(base + 3, 2, _sane(), sentinel)  # recovery: a fresh sane GCS is always answered
    got = g.answers(sentinel)
    sent = set(range(index0, sentinel))
    assert got & sent == expect, (events, sorted(got & sent), sorted(expect))
    _campaign["examples"] += 1
    _campaign["frames"] += len(events)
    _campaign["answered"] += len(expect)


def test_campaign_report_and_the_stop_line(keyed):
    assert keyed.alive()
    ts = keyed.gcs.vehicle_ts
    assert ts == sorted(set(ts)) and max(ts) <= _sane() + MAX_AHEAD_TICKS
    REPORT.append(f"  campaign: {_campaign['examples']} orderings, {_campaign['frames']} keyed frames, "
                  f"{_campaign['answered']} answered as the policy predicts, {_campaign['future']} refused as too "
                  f"far ahead; every sentinel GCS answered")
    keyed.stop()
    line = next(l for l in keyed.log().splitlines() if "signing:" in l)
    assert int(re.search(r"(\d+) too far ahead", line)[1]) == keyed.n_future, line


# ================================================================== SETUP_SIGNING without a key
def test_setup_signing_without_a_key_is_refused_unless_allowed(tmp_path):
    svc = ServiceProc(tmp_path, speedup=10)
    c = svc.client
    try:
        svc.up()
        c.mav.setup_signing_send(1, 1, list(KEY), 0)
        c.wait(lambda m: any("SETUP_SIGNING" in t for _, _, t in c.texts), 10, "the refusal")
        text = next(t for _, _, t in c.texts if "SETUP_SIGNING" in t)
        assert text.startswith("SETUP_SIGNING refused: no key is set") and "--allow-setup-signing" in text
        # still unsigned: an unsigned command is answered
        assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == \
            M.MAV_RESULT_ACCEPTED
    finally:
        svc.close()
    assert "MAVLink signing on" not in svc.log()
    REPORT.append(f"  SETUP_SIGNING with no key and no --allow-setup-signing: refused: {text!r}")
