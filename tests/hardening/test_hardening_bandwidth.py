"""Issue 11, class 8 (the bandwidth part): rate requests live within a per-link budget.

Found: 31 unauthenticated messages raised the tlog to 1.24 MB/s (107 GB/day).  Now every link
has a budget (``--mavlink-rate``, bytes per simulated second, default
``streams.DEFAULT_BUDGET_B_S``, as PX4's ``-r``): SET_MESSAGE_INTERVAL beyond it is ACCEPTED
at the rate that fits, with a STATUSTEXT saying so (GET_MESSAGE_INTERVAL reports it), or DENIED
when nothing is left; REQUEST_DATA_STREAM likewise, reported in one STATUSTEXT.

The campaign: the found 31 requests; a property test of the schedule (any request sequence,
any budget: never above the budget, a request that fits is granted exactly); a live flood of
300 random requests in random order under a small budget.  The bytes the vehicle sent per
simulated second are measured from every datagram the client received, by the vehicle's clock.
"""

from __future__ import annotations

import random
import socket
import threading
import time

import pytest
from hypothesis import given, settings, strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from support.mavlink_client import Client
from support.service import ServiceProc
from tiltrotor_sitl.mavlink.codec import Telemetry
from tiltrotor_sitl.mavlink.streams import DEFAULT_BUDGET_B_S, MAX_INTERVAL_US, MIN_INTERVAL_US, StreamSchedule
from support.hostile import M

REPORT: list[str] = []
#: every message the vehicle can stream (its builders), so the property covers each profile's ids
STREAMABLE = tuple(sorted(Telemetry(None, None, 0).streamable))
#: the streamable ids when the 31 requests were found (README "Hardening report" class 8): the regression replays those
FOUND_IDS = (0, 1, 24, 30, 31, 32, 33, 36, 42, 74, 85, 105, 111, 147, 242, 245, 251, 252, 331, 2, 375)


class Capture:
    """Every datagram the vehicle sent to the client, kept raw by a thread (so this Python
    client never has to keep up with a fast stream) and parsed after the run: bytes by the
    vehicle's own clock (the latest time_boot_ms), the COMMAND_ACKs of SET_MESSAGE_INTERVAL,
    STATUSTEXTs (chunks joined) and MESSAGE_INTERVALs.  (The tlog is no measure of what was
    sent: it keeps a rate floor of its own.)"""

    def __init__(self, client: Client):
        self.sock = client.conn.port
        self.sock.settimeout(0.2)
        self.datagrams: list[bytes] = []
        self.running = True
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        while self.running:
            try:
                self.datagrams.append(self.sock.recv(65535))
            except socket.timeout:
                continue
            except OSError:
                return

    def finish(self) -> None:
        self.running = False
        self.thread.join(5)
        dec = mavlink2.MAVLink(None)
        dec.robust_parsing = True
        self.sent: list[tuple[float, int]] = []
        self.acks: list[tuple[float, int]] = []
        self.intervals: dict[int, int] = {}
        self.texts: list[str] = []
        chunks: dict[int, dict[int, str]] = {}
        t = 0.0
        for data in self.datagrams:
            for m in dec.parse_buffer(data) or []:
                kind = m.get_type()
                if kind == "BAD_DATA":
                    continue
                tb = getattr(m, "time_boot_ms", None)
                if tb is not None and kind != "SYSTEM_TIME":
                    t = max(t, tb / 1000)
                self.sent.append((t, len(m.get_msgbuf())))
                if kind == "COMMAND_ACK" and m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                    self.acks.append((t, m.result))
                elif kind == "MESSAGE_INTERVAL":
                    self.intervals[m.message_id] = m.interval_us
                elif kind == "STATUSTEXT":
                    part = chunks.setdefault(m.id, {})
                    part[m.chunk_seq] = m.text
                    if len(m.text) < 50 or not m.id:
                        self.texts.append("".join(part[k] for k in sorted(part)))
                        del chunks[m.id]

    def rate(self, t_from_s: float, t_to_s: float) -> float:
        """Bytes per simulated second sent between two simulation times."""
        return sum(n for t, n in self.sent if t_from_s <= t < t_to_s) / (t_to_s - t_from_s)

    def summary(self) -> dict[str, int]:
        return {"accepted": sum(r == M.MAV_RESULT_ACCEPTED for _, r in self.acks),
                "denied": sum(r == M.MAV_RESULT_DENIED for _, r in self.acks),
                "limited": sum("limited to" in t for t in self.texts),
                "no_room": sum("no bandwidth left" in t for t in self.texts)}


def _send_requests(c: Client, reqs) -> None:
    for mid, iv in reqs:  # fire and forget: the answers are read from the capture
        c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, iv, 0, 0, 0, 0, 0)
        time.sleep(0.002)


def _capture_run(svc: ServiceProc, send) -> Capture:
    """Start the service, capture what it sends while ``send(client)`` asks, to the run's end."""
    cap = None
    try:
        svc.up()
        cap = Capture(svc.client)
        send(svc.client)
        assert svc.proc.wait(120) == 0
    finally:
        if cap is not None:
            cap.running = False
        svc.close()
    cap.finish()
    return cap


def test_found_31_rate_requests_stay_within_the_budget(tmp_path):
    svc = ServiceProc(tmp_path, "--duration", "40", speedup=4, profile="gcs")

    def send(c: Client) -> None:
        _send_requests(c, [(mid, 1000) for mid in FOUND_IDS] + [(mid, 1000) for mid in FOUND_IDS[:10]])
        c.mav.command_long_send(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                                0, 0, 0, 0, 0, 0)

    log = _capture_run(svc, send)
    seen = log.summary()
    assert seen["accepted"] + seen["denied"] == 31 and seen["denied"] >= 1 and seen["limited"] >= 1, seen
    assert seen["denied"] == seen["no_room"]  # every refusal says why
    assert log.intervals[M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW] >= MIN_INTERVAL_US  # the granted interval, readable
    t_req = log.acks[-1][0]
    rate = log.rate(t_req + 2, 38)
    tlog_mb_s = (svc.out / "flight.tlog").stat().st_size / 40 / 1e6  # with the tlog's own rate floor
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

    def send(c: Client) -> None:
        for _ in range(30):  # MAVProxy's request, every group at 1 kHz, interleaved
            c.mav.request_data_stream_send(1, 1, rng.choice([0, 1, 2, 3, 6, 10, 11, 12]), 1000, 1)
        _send_requests(c, [(rng.choice(STREAMABLE), rng.choice([1000, 2000, 5000, 20_000, 0, -1,
                                                                 rng.randrange(1000, 10**6)]))
                           for _ in range(270)])

    log = _capture_run(svc, send)
    seen = log.summary()
    rate = log.rate(log.acks[-1][0] + 2, 58)
    REPORT.append(f"  300 random requests (30 REQUEST_DATA_STREAM at 1 kHz) under --mavlink-rate {budget}: "
                  f"{seen['accepted']} accepted ({seen['limited']} limited), {seen['denied']} denied; then "
                  f"{rate:.0f} B per simulated s")
    assert rate <= budget and seen["accepted"] + seen["denied"] == 270
    assert "streams need" in svc.log()  # the gcs profile (22 kB/s) was slowed to fit, and said so
    assert any(t.startswith("REQUEST_DATA_STREAM") for t in log.texts)  # its clamps said in a STATUSTEXT
    assert "Traceback" not in svc.log()


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "bandwidth budget (README Hardening report, class 8):", *REPORT]))
