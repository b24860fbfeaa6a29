"""Issue 11, class 8 (the bandwidth part): rate requests live within a per-link budget.

Found: 31 unauthenticated messages raised the tlog to 1.24 MB/s (107 GB/day).  Now every link
has a budget (``--mavlink-rate``, bytes per simulated second, default
``streams.DEFAULT_BUDGET_B_S``, as PX4's ``-r``): SET_MESSAGE_INTERVAL beyond it is ACCEPTED
at the rate that fits, with a STATUSTEXT saying so (GET_MESSAGE_INTERVAL reports it), or DENIED
when nothing is left; REQUEST_DATA_STREAM likewise, reported in one STATUSTEXT.

The campaign: the found 31 requests; a property test of the schedule (any request sequence,
any budget: never above the budget, a request that fits is granted exactly); a live flood of
300 random requests in random order under a small budget.  The bytes the vehicle sent per
simulated second are measured from the run's tlog (frames from system 1, by their stamps).
"""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings, strategies as st
from pymavlink import mavutil

from conftest_mavlink import Client, ServiceProc
from tiltrotor_sitl.mavlink.streams import DEFAULT_BUDGET_B_S, MAX_INTERVAL_US, MIN_INTERVAL_US, StreamSchedule
from support.hostile import M

REPORT: list[str] = []
STREAMABLE = (0, 1, 24, 30, 31, 32, 33, 36, 42, 74, 85, 105, 111, 147, 242, 245, 251, 252, 331, 2, 375)


def _tlog_rate(path, t_from_s: float, t_to_s: float) -> float:
    """Bytes the vehicle sent per simulated second between two simulation times (tlog stamps)."""
    log = mavutil.mavlink_connection(str(path), dialect="common")
    t0 = None
    total = 0
    while True:
        m = log.recv_match()
        if m is None:
            break
        if t0 is None:
            t0 = m._timestamp
        t = m._timestamp - t0
        if m.get_srcSystem() == 1 and t_from_s <= t < t_to_s:
            total += len(m.get_msgbuf())
    log.close()
    return total / (t_to_s - t_from_s)


def _requests(c: Client, reqs) -> dict[str, int]:
    """Send SET_MESSAGE_INTERVAL requests; count the ACK results and clamp STATUSTEXTs."""
    seen = {"accepted": 0, "denied": 0, "limited": 0, "refused_text": 0}
    for mid, iv in reqs:
        ack = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, iv)
        seen["accepted" if ack.result == M.MAV_RESULT_ACCEPTED else "denied"] += 1
    c.wait_sim(c.t_ms + 500)
    seen["limited"] = sum("limited to" in t for _, _, t in c.texts)
    seen["refused_text"] = sum("no bandwidth left" in t for _, _, t in c.texts)
    return seen


def test_found_31_rate_requests_stay_within_the_budget(tmp_path):
    svc = ServiceProc(tmp_path, "--duration", "40", speedup=4, profile="gcs")
    c = svc.client
    try:
        c.wait_type("HEARTBEAT", 30)
        reqs = [(mid, 1000) for mid in STREAMABLE] + [(mid, 1000) for mid in STREAMABLE[:10]]
        seen = _requests(c, reqs)
        # what the vehicle says it grants, per stream (MESSAGE_INTERVAL)
        c.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)
        mi = c.wait_type("MESSAGE_INTERVAL", 5, lambda m: m.message_id == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)
        t_req = c.t_ms / 1000
        assert svc.proc.wait(120) == 0
    finally:
        svc.close()
    assert seen["accepted"] + seen["denied"] == 31 and seen["denied"] >= 1 and seen["limited"] >= 1, seen
    assert mi.interval_us >= MIN_INTERVAL_US
    rate = _tlog_rate(svc.out / "flight.tlog", t_req + 2, 38)
    tlog_mb_s = (svc.out / "flight.tlog").stat().st_size / 40 / 1e6
    REPORT.append(f"  31 requests for 1 kHz: {seen}; the vehicle then sent {rate:.0f} B per simulated s "
                  f"(budget {DEFAULT_BUDGET_B_S}); tlog {tlog_mb_s:.3f} MB per simulated s (was 1.24)")
    # the budget counts frames at full signed size: what goes out (zero-trimmed, unsigned) is below
    assert rate <= DEFAULT_BUDGET_B_S
    assert "Traceback" not in svc.log()


SIZES = st.dictionaries(st.sampled_from(STREAMABLE), st.integers(10, 300), min_size=len(STREAMABLE),
                        max_size=len(STREAMABLE))


@settings(max_examples=200, deadline=None)
@given(sizes=SIZES, budget=st.integers(2_000, 400_000), profile=st.sampled_from(("gcs", "api", "minimal")),
       reqs=st.lists(st.tuples(st.sampled_from(STREAMABLE), st.one_of(st.integers(-1, 0), st.integers(1, 2_000_000))),
                     max_size=60))
def test_no_request_sequence_exceeds_the_budget(sizes, budget, profile, reqs):
    size_of = sizes.__getitem__
    s = StreamSchedule(profile, 0)
    s.scale_to(budget, size_of)
    assert s.bandwidth_B_s(size_of) <= budget * (1 + 1e-9) or all(sl[0] >= MAX_INTERVAL_US for sl in s.streams.values())
    for mid, iv in reqs:
        before = s.bandwidth_B_s(size_of)
        if iv <= 0:
            want = s.defaults.get(mid, -1) if iv == 0 else -1
        else:
            want = iv
        if want < 0:
            s.set_interval(mid, -1, 0)
            continue
        granted = s.fit_interval(mid, want, budget, size_of)
        room = budget - s.bandwidth_B_s(size_of, exclude=mid)
        if granted is None:
            assert size_of(mid) * 1e6 / MAX_INTERVAL_US > room - 1e-9
            assert s.bandwidth_B_s(size_of) == before
            continue
        assert granted >= max(MIN_INTERVAL_US, want)
        if size_of(mid) * 1e6 / max(MIN_INTERVAL_US, want) <= room:
            assert granted == max(MIN_INTERVAL_US, want)  # a request that fits is granted exactly
        s.set_interval(mid, granted, 0)
        if before <= budget:
            assert s.bandwidth_B_s(size_of) <= budget * (1 + 1e-9)


def test_a_flood_of_random_requests_under_a_small_budget(tmp_path):
    budget = 20_000
    rng = random.Random(8)
    svc = ServiceProc(tmp_path, "--duration", "60", "--mavlink-rate", str(budget), speedup=10, profile="gcs")
    c = svc.client
    try:
        c.wait_type("HEARTBEAT", 30)
        assert any("need" in t and "link budget" in t for _, _, t in c.texts) or "streams need" in svc.log()
        for _ in range(30):  # MAVProxy's request, every group at 1 kHz, interleaved
            c.mav.request_data_stream_send(1, 1, rng.choice([0, 1, 2, 3, 6, 10, 11, 12]), 1000, 1)
        reqs = [(rng.choice(STREAMABLE), rng.choice([1000, 2000, 5000, 20_000, 0, -1, rng.randrange(1000, 10**6)]))
                for _ in range(270)]
        seen = _requests(c, reqs)
        for mid in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYS_STATUS):  # keep two alive for the check
            c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 0)
        t_req = c.t_ms / 1000
        assert svc.proc.wait(120) == 0
    finally:
        svc.close()
    rate = _tlog_rate(svc.out / "flight.tlog", t_req + 2, 58)
    REPORT.append(f"  300 random requests (30 REQUEST_DATA_STREAM at 1 kHz) under --mavlink-rate {budget}: "
                  f"{seen['accepted']} accepted ({seen['limited']} limited), {seen['denied']} denied; then "
                  f"{rate:.0f} B per simulated s")
    assert rate <= budget and seen["accepted"] + seen["denied"] == 270
    assert "REQUEST_DATA_STREAM" in svc.log()  # its clamps said in a STATUSTEXT
    assert "Traceback" not in svc.log()


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "bandwidth budget (issue 11, class 8):", *REPORT]))
