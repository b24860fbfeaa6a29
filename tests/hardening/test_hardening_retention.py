"""Issue 11, class 8 (log retention): the run folder has a size cap, the tlog a rate floor.

* ``run --max-log-mb N``: flight.tlog + state.csv together never exceed N MB; at the cap both
  stop at a whole record, one STATUSTEXT says so, the vehicle flies on and the stop line
  names what was not written.  Campaign: caps from 50 kB to 2 MB, paced and max speed, no
  state table / a 1 kHz one, and streams raised by rate requests.
* The tlog's rate floor: 31 rate requests for 1 kHz streams (the found instance: 1.24 MB/s
  on the tlog) leave each message at most TLOG_MAX_HZ per link in the tlog, while the
  link itself sends what its budget allows.
* GB/day at defaults, measured (the README's resource bounds quote it).
"""

from __future__ import annotations

import collections
import re
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as v20

from support.service import ROOT, ServiceProc
from support.pilot import arm_and_takeoff
from test_hardening_shutdown import _state_whole, _tlog_frames
from tiltrotor_sitl.telemetry.recorder import DEFAULT_MAX_LOG_MB, TLOG_BURST, TLOG_MAX_HZ

M = v20
REPORT: list[str] = []
CAP_TEXT = "Logging stopped: the run folder reached --max-log-mb"


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "log retention:", *REPORT]))


def _folder_bytes(out) -> int:
    return sum(p.stat().st_size for p in out.iterdir() if p.is_file())


def _raise_streams(c, hz: float = 1000.0) -> int:
    """SET_MESSAGE_INTERVAL for every stream id the vehicle knows; returns how many were asked."""
    ids = [M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
           M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_ODOMETRY,
           M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_VFR_HUD,
           M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_GPS_RAW_INT,
           M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_SYSTEM_TIME,
           M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, M.MAVLINK_MSG_ID_TIMESYNC]
    asked = 0
    for k in range(31):  # the found instance: 31 requests
        c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ids[k % len(ids)], 1e6 / hz, 0, 0, 0, 0, 0)
        asked += 1
        c.recv(0.01)
    return asked


# ------------------------------------------------------------------ the cap
@pytest.mark.parametrize("cap_mb,speedup,extra,raise_rates", [
    (0.5, "20", [], False),
    (0.05, "20", [], False),  # smaller than one flush of the tlog at 20x
    (2.0, "max", [], True),  # raised streams at max speed
    (0.3, "20", ["--state-rate", "0"], False),  # the tlog alone
    (0.3, "20", ["--state-rate", "1000"], False),  # a state table bigger than the tlog
    (1.0, "20", ["--mavlink-rate", "10000000"], True),  # no link budget: the tlog floor and the cap hold
], ids=lambda v: str(v))
def test_the_run_folder_stops_at_its_cap_and_the_vehicle_flies_on(tmp_path, cap_mb, speedup, extra, raise_rates):
    svc = ServiceProc(tmp_path, "--max-log-mb", str(cap_mb), *extra, speedup=speedup)
    c = svc.client
    try:
        svc.up()
        if raise_rates:
            _raise_streams(c)
        c.wait(lambda m: any(CAP_TEXT in t for _, _, t in c.texts), 180, "the cap's STATUSTEXT")
        if speedup != "max" and not raise_rates:  # (a Python client cannot command through 1 kHz streams)
            arm_and_takeoff(c, 3.0)  # and it flies on
        c.wait_sim(c.t_ms + 3000, 90)
        assert svc.stop() == 0
    finally:
        svc.close()
    log = svc.log()
    assert "Traceback" not in log
    caps = [t for _, _, t in c.texts if CAP_TEXT in t]
    assert len(caps) == 1, caps  # reported once
    total = _folder_bytes(svc.out)
    assert 0 < total <= cap_mb * (1 << 20), (total, cap_mb)
    frames = _tlog_frames(svc.out / "flight.tlog")
    rows = _state_whole(svc.out / "state.csv") if (svc.out / "state.csv").exists() else 0
    warn = [l for l in log.splitlines() if "run folder is incomplete" in l and "--max-log-mb" in l]
    assert len(warn) == 1 and "not written" in warn[0], log[-1500:]
    REPORT.append(f"  --max-log-mb {cap_mb:g} ({speedup}x{' ' + ' '.join(extra) if extra else ''}"
                  f"{', 31 rate requests' if raise_rates else ''}): stopped at {total} B, one STATUSTEXT, "
                  f"tlog {len(frames)} whole frames, state table {rows} whole rows, flew on; stop line: "
                  f"{warn[0].split('; not written: ')[-1]} not written")


def test_the_cap_is_refused_when_not_positive(tmp_path):
    for bad in ("0", "-1", "nan", "inf"):
        r = subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--no-zenoh", "--no-default-links",
                            "--mavlink", "udpin:127.0.0.1:0", "--max-log-mb", bad, "--out", str(tmp_path / bad)],
                           cwd=ROOT, capture_output=True, text=True, timeout=60)
        lines = (r.stdout + r.stderr).strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "--max-log-mb" in lines[0], (bad, r.returncode, lines)
    REPORT.append("  --max-log-mb 0, -1, nan, inf: exit 2, one line each")


# ------------------------------------------------------------------ the rate floor
def test_rate_requests_do_not_raise_the_tlog_above_its_floor(tmp_path):
    """The found instance: 31 rate requests.  With the link budget lifted (so the link really
    sends 1 kHz), the tlog still records each message at most TLOG_MAX_HZ."""
    svc = ServiceProc(tmp_path, "--mavlink-rate", "10000000", speedup=2)
    c = svc.client
    got = collections.Counter()
    try:
        svc.up()
        asked = _raise_streams(c)
        c.wait_sim(c.t_ms + 1000, 60)  # the requests are in effect
        t1 = c.t_ms
        c.listeners.append(lambda m: got.update([m.get_type()]) if m.get_srcSystem() == 1 else None)
        c.wait_sim(t1 + 4000, 120)
        t2 = c.t_ms
        assert svc.stop() == 0
    finally:
        svc.close()
    span_s = (t2 - t1) / 1000
    frames = _tlog_frames(svc.out / "flight.tlog")
    t0 = frames[0][0]
    logged = collections.Counter(m.get_type() for ts, m in frames
                                 if m.get_srcSystem() == 1 and t1 / 1000 <= ts - t0 <= t2 / 1000)
    bound = TLOG_MAX_HZ * span_s + TLOG_BURST + 2
    worst = max(logged.values())
    assert worst <= bound, logged.most_common(3)
    sent_fast = got["ATTITUDE"] / span_s
    assert sent_fast > 2 * TLOG_MAX_HZ, got.most_common(3)  # the link itself sent faster than the floor
    thinned = int(re.search(r"tlog: (\d+) frames above the rate floor", svc.log())[1])
    assert thinned > 0
    REPORT.append(f"  {asked} rate requests for 1 kHz (link budget lifted): the client got ATTITUDE at "
                  f"{sent_fast:.0f} Hz, the tlog at most {worst / span_s:.0f} Hz per message "
                  f"({TLOG_MAX_HZ:g} Hz floor); {thinned} frames not recorded")


# ------------------------------------------------------------------ GB/day at defaults
def test_gb_per_day_at_defaults(tmp_path):
    """The default links (GCS and API profiles), the default state table, --speedup max for
    120 s of simulation; bytes per simulated day.  The README quotes the figure."""
    out = tmp_path / "run"
    sim_s = 120
    r = subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--no-zenoh", "--instance", "9",
                        "--speedup", "max", "--duration", str(sim_s), "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-1500:]
    total = _folder_bytes(out)
    gb_day = total / sim_s * 86400 / 1e9
    hours_to_cap = DEFAULT_MAX_LOG_MB * (1 << 20) / (total / sim_s) / 3600
    assert 3.5 <= gb_day <= 5.0, gb_day  # the README: 4.3 GB/day
    REPORT.append(f"  defaults (gcs + api links, 50 Hz state table): {total / sim_s / 1e3:.1f} kB per simulated s = "
                  f"{gb_day:.2f} GB/day; the default cap ({DEFAULT_MAX_LOG_MB} MB) is reached after "
                  f"{hours_to_cap:.1f} h")
