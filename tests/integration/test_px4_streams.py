"""Every link streams exactly PX4's table : message by message, rate by rate.

The table is ``tiltrotor_sitl/mavlink/px4_streams.py`` (PX4's ``streams_mode_normal`` /
``streams_mode_onboard`` and SITL's GCS overrides, minus what the vehicle declines, each with a
reason).  The real service runs with a gcs, an api and a minimal link, each ``udpout`` to its
own UDP socket on 127.0.0.1 that never sends (so no client changes a rate); every message is
counted over a 20 s window of the vehicle's own clock (``time_boot_ms``) and held to the
table.  A second test holds the decided lifetime of a client's rate change: it lasts while
the client talks and ends PEER_EXPIRY_S (10 s) after the link's last client went silent.
"""

from __future__ import annotations

import select
import socket
import time

from pymavlink.dialects.v20 import common as mav

from support.service import ServiceProc
from tiltrotor_sitl.mavlink import px4_streams
from tiltrotor_sitl.mavlink.codec import Telemetry
from tiltrotor_sitl.mavlink.streams import PROFILE_RATES_HZ

SPEEDUP = 4
T0_S, WINDOW_S = 3.0, 20.0
#: messages a link carries besides its streams (events, answers)
EVENTS = {"STATUSTEXT", "COMMAND_ACK", "MISSION_ITEM_REACHED", "PARAM_VALUE"}


def _expected(profile: str) -> dict[str, float]:
    return {mav.mavlink_map[m].msgname: hz for m, hz in PROFILE_RATES_HZ[profile].items()}


def test_table_is_one_definition_and_every_message_is_built_or_declined():
    built = {mav.mavlink_map[m].msgname for m in Telemetry(None, None, 0).streamable}
    for profile, lst in px4_streams.PX4_PROFILE_LISTS.items():
        names = _expected(profile)
        for stream, hz in (lst or {}).items():
            msg = px4_streams.message_name(stream)
            if stream in px4_streams.DECLINED:
                assert msg not in names, (profile, msg)
                continue
            assert msg in built, f"{stream}: neither built nor declined"
            want = px4_streams.UNLIMITED_SOURCE_HZ[stream] if hz == px4_streams.UNLIMITED else hz
            assert names[msg] == want, (profile, stream)
    every_px4 = set(px4_streams.PX4_NORMAL) | set(px4_streams.PX4_ONBOARD) | set(px4_streams.PX4_SITL_GCS_OVERRIDES)
    assert set(px4_streams.DECLINED) <= every_px4  # no stale reasons
    assert not set(px4_streams.WHILE_ACTIVE) & set(px4_streams.DECLINED)
    assert all(len(r.splitlines()) == 1 and r for r in px4_streams.DECLINED.values())
    api = _expected("api")  # what MAVSDK's telemetry needs on the API link (docs/mavlink.md "Streams")
    for name in ("GPS_RAW_INT", "BATTERY_STATUS", "VFR_HUD", "ALTITUDE", "POSITION_TARGET_LOCAL_NED",
                 "ESTIMATOR_STATUS", "HOME_POSITION", "SYS_STATUS", "EXTENDED_SYS_STATE"):
        assert name in api, name


class Counter:
    """One link's messages, counted while the link's own vehicle clock is inside the window."""

    def __init__(self) -> None:
        self.parser = mav.MAVLink(None)
        self.parser.robust_parsing = True
        self.clock_ms = 0
        self.counts: dict[str, int] = {}
        self.seen: dict[str, int] = {}  # every message, in or out of the window

    def feed(self, data: bytes) -> None:
        for m in self.parser.parse_buffer(data) or []:
            kind = m.get_type()
            if kind == "BAD_DATA":
                continue
            self.seen[kind] = self.seen.get(kind, 0) + 1
            tb = getattr(m, "time_boot_ms", None)
            if tb is not None and kind != "SYSTEM_TIME":
                self.clock_ms = max(self.clock_ms, tb)
            if T0_S * 1000 <= self.clock_ms < (T0_S + WINDOW_S) * 1000:
                if kind.startswith("NAMED_VALUE_"):  # one stream, several named values: count each
                    kind = f"{kind}:{m.name}"
                self.counts[kind] = self.counts.get(kind, 0) + 1


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def test_every_link_streams_px4s_table_in_vehicle_time(tmp_path):
    socks = {p: _socket() for p in ("gcs", "minimal")}
    extra = []
    for p, s in socks.items():
        extra += ["--mavlink", f"{p}@udpout:127.0.0.1:{s.getsockname()[1]}"]
    svc = ServiceProc(tmp_path, "--duration", str(T0_S + WINDOW_S + 5), *extra, speedup=SPEEDUP, profile="api")
    socks["api"] = svc.client.conn.port  # the api link goes to the harness client's socket; it never sends
    socks["api"].setblocking(False)
    counters = {p: Counter() for p in socks}
    by_fd = {s.fileno(): p for p, s in socks.items()}
    try:
        end = time.time() + 240  # a bound for a loaded machine; the rates are judged in vehicle time
        done_ms = (T0_S + WINDOW_S + 0.5) * 1000
        while time.time() < end and min(counters["gcs"].clock_ms, counters["api"].clock_ms) < done_ms:
            ready, _, _ = select.select(list(socks.values()), [], [], 0.5)
            for s in ready:
                for _ in range(256):
                    try:
                        data = s.recv(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    counters[by_fd[s.fileno()]].feed(data)
    finally:
        svc.close()
        for p in ("gcs", "minimal"):
            socks[p].close()
    assert "link budget" not in svc.log() and "slowed" not in svc.log(), svc.log()[-2000:]
    report = []
    for profile in ("gcs", "api"):
        c = counters[profile]
        assert c.clock_ms >= (T0_S + WINDOW_S) * 1000, (profile, c.clock_ms)
        # what goes out only while its source exists (an orbit): absent on an idle vehicle
        want = {k: hz for k, hz in _expected(profile).items() if k not in px4_streams.WHILE_ACTIVE}
        got = {k.split(":")[0] for k in c.counts}
        assert got - EVENTS == set(want), (profile, sorted(got - EVENTS - set(want)), sorted(set(want) - got))
        for name, hz in want.items():
            keys = [k for k in c.counts if k.split(":")[0] == name]
            for k in keys:
                n = c.counts[k]
                expected = hz * WINDOW_S
                report.append(f"{profile}:{k}={n}/{expected:g}")
                assert abs(n - expected) <= 1 + 0.01 * expected, (profile, k, n, expected)
    print("\n[streams] counts over 20 s of vehicle time: " + " ".join(report))
    # the minimal link has no vehicle clock of its own (HEARTBEAT only): it carried nothing else
    seen = counters["minimal"].seen
    # (MISSION_CURRENT is also sent on every link when the mission state changes, e.g. at start)
    assert set(seen) <= {"HEARTBEAT", "MISSION_CURRENT"} | EVENTS and seen.get("HEARTBEAT", 0) >= WINDOW_S - 1, seen


def _rate_hz(c, kind: str, window_ms: int, timeout: float = 60.0) -> float:
    """``kind`` messages per second of vehicle time over the next ``window_ms`` of it."""
    c.wait_type("ATTITUDE", 30)
    start = c.t_ms
    n = 0
    end = time.time() + timeout
    while time.time() < end and c.t_ms < start + window_ms:
        m = c.recv(0.5)
        if m is not None and m.get_type() == kind and start < m.time_boot_ms <= start + window_ms:
            n += 1
    assert c.t_ms >= start + window_ms, "the vehicle clock stalled"
    return n * 1000.0 / window_ms


def test_group_rates_last_while_the_client_talks_and_set_intervals_last_for_good(tmp_path):
    """REQUEST_DATA_STREAM's rates end PEER_EXPIRY_S after the link's last frame; a
    SET_MESSAGE_INTERVAL rate lasts for the link's life, as in PX4 (rates.py)."""
    svc = ServiceProc(tmp_path, speedup=2, profile="api")
    c = svc.client
    try:
        svc.up()
        assert _rate_hz(c, "GLOBAL_POSITION_INT", 2000) >= 49  # PX4's onboard default, 50 Hz
        # dronekit's / MAVProxy's request: every group at 4 Hz; then one stream by SET_MESSAGE_INTERVAL
        c.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_ALL, 4, 1)
        c.set_interval(mav.MAVLINK_MSG_ID_ATTITUDE, 20)
        # the client lives on (HEARTBEAT at 1 Hz wall, as every GCS sends) for longer than the expiry
        alive_until = time.time() + 12.0
        next_hb = 0.0
        while time.time() < alive_until:
            if time.time() >= next_hb:
                c.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_hb = time.time() + 1.0
            c.recv(0.2)
        c.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert abs(_rate_hz(c, "GLOBAL_POSITION_INT", 4000, timeout=30) - 4.0) <= 0.5  # kept while it talks
        # then the client goes silent: after PEER_EXPIRY_S the group rates are PX4's defaults again
        end = time.time() + 90
        while time.time() < end and "back to their" not in svc.log():
            c.recv(0.2)
        assert "back to their api defaults" in svc.log(), svc.log()[-2000:]
        assert _rate_hz(c, "GLOBAL_POSITION_INT", 2000) >= 49
        assert abs(_rate_hz(c, "ATTITUDE", 2000) - 20.0) <= 1.0  # SET_MESSAGE_INTERVAL's rate lasts
        assert svc.alive()
    finally:
        svc.close()
