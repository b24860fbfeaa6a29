"""Issue 5, soak: the service at --speedup max with all default streams on a GCS and an API
link (drained by reader threads), a circle flown as an AUTO.MISSION (re-started at each end),
and a Zenoh logger recording ``state``.  Checked:

* memory: the service's RSS grows by < 5% from the end of the warm-up (first 20%) to the end;
* no time-dependent slowdown: the service's CPU time per simulated second (utime + stime from
  /proc, sampled against the vehicle clock) in the last quarter of the run is at most 1.2x the
  first quarter's over the hour (2x in the 15-minute CI run, whose quarters are a few seconds).
  CPU time, not wall time: the work per simulated second is what grows if something leaks
  into the loop, and other jobs on a shared machine stretch wall time but hardly CPU time.
  The real-time factors of the first and last quarters are reported, not asserted;
* zero gaps: the logger found no missing sequence number and got every 50 Hz sample; the
  service's state table has a row every 20 ms; its heartbeat never skipped.

The default run simulates 15 minutes (CI); the full hour is ``@pytest.mark.slow``:
    .venv/bin/python -m pytest -s -m slow tests/hardening/test_soak.py
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import pyarrow.csv as pacsv
import pytest
from pymavlink import mavutil

from support.mavlink_client import Client
from support.service import ROOT, STARTUP_TIMEOUT_S
from support.net import free_port

M = mavutil.mavlink
STATE_HZ = 50


class Drain(threading.Thread):
    """Reads a link as fast as it can; notes the vehicle clock (from time_boot_ms) against wall time."""

    def __init__(self):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.datagrams = 0
        self.bytes = 0
        self.clock: list[tuple[float, float]] = []  # (wall s, sim s)
        self.stop_flag = threading.Event()

    def run(self):
        mav = mavutil.mavlink.MAVLink(None)
        mav.robust_parsing = True
        next_probe = 0.0
        while not self.stop_flag.is_set():
            try:
                data = self.sock.recv(65535)
            except socket.timeout:
                continue
            except OSError:
                return
            self.datagrams += 1
            self.bytes += len(data)
            now = time.monotonic()
            if now >= next_probe:  # decode now and then, for the clock
                next_probe = now + 0.25
                for m in mav.parse_buffer(data) or []:
                    tb = getattr(m, "time_boot_ms", None)
                    if tb:
                        self.clock.append((now, tb / 1000))
                        break


TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    """utime + stime of a process, s (/proc/PID/stat fields 14 and 15)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S


def _rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS")


def _circle_mission(c, lat0, lon0, radius_m=5.0, n=8, alt=3.0):
    """Upload: TAKEOFF, n waypoints on a circle (first one again at the end)."""
    dlat = radius_m / 6_371_000 * 180 / math.pi
    dlon = dlat / math.cos(math.radians(lat0))
    items = [(M.MAV_CMD_NAV_TAKEOFF, lat0, lon0)]
    for k in range(n + 1):
        a = 2 * math.pi * k / n
        items.append((M.MAV_CMD_NAV_WAYPOINT, lat0 + dlat * math.sin(a), lon0 + dlon * math.cos(a)))
    c.mav.mission_count_send(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
    while True:
        m = c.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 20,
                   "mission upload")
        if m.get_type() == "MISSION_ACK":
            assert m.type == M.MAV_MISSION_ACCEPTED, m
            return len(items)
        cmd, lat, lon = items[m.seq]
        c.mav.mission_item_int_send(1, 1, m.seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1, 0, 0.5, 0,
                                    math.nan, int(lat * 1e7), int(lon * 1e7), alt, M.MAV_MISSION_TYPE_MISSION)


def soak(tmp: Path, sim_s: float) -> dict:
    gcs, api = Drain(), Drain()
    gcs.start()
    api.start()
    ctl = Client()
    zport = free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    out = tmp / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--no-default-links", "--speedup", "max",
           "--mavlink", f"gcs@udpout:127.0.0.1:{gcs.port}", "--mavlink", f"api@udpout:127.0.0.1:{api.port}",
           "--mavlink", f"minimal@udpout:127.0.0.1:{ctl.port}", "--zenoh-listen", endpoint,
           "--duration", str(sim_s), "--out", str(out)]
    log = tmp / "service.log"
    logpath = tmp / "zenoh.csv"
    logger_cmd = [sys.executable, "-m", "tiltrotor_sitl.cli", "log", "--zenoh-connect", endpoint, "--out",
                  str(logpath), "--format", "csv", "--until-gone", "--wait", "60", "--quiet"]
    svc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT)
    rss: list[tuple[float, int]] = []
    cpu: list[tuple[float, float]] = []  # (vehicle s, service CPU s)
    restarts = 0
    logger = None
    try:
        ctl.wait_type("HEARTBEAT", STARTUP_TIMEOUT_S)
        # the service listens on Zenoh from its start: the logger joins at once (it records from
        # the sample it joins at; the sidecar says which)
        logger = subprocess.Popen(logger_cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
        ctl.set_interval(M.MAVLINK_MSG_ID_MISSION_CURRENT, 5)
        ctl.set_interval(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 5)  # the vehicle clock on this light link
        home = ctl.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) and \
            ctl.wait_type("HOME_POSITION", 10)
        n_items = _circle_mission(ctl, home.latitude * 1e-7, home.longitude * 1e-7)
        assert ctl.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert ctl.command(M.MAV_CMD_MISSION_START, 0, n_items - 1).result == M.MAV_RESULT_ACCEPTED
        next_rss = 0.0
        while svc.poll() is None:
            m = ctl.recv(0.2)
            now = time.monotonic()
            if now >= next_rss:
                next_rss = now + 0.5
                try:
                    rss.append((now, _rss_kb(svc.pid)))
                    cpu.append((ctl.t_ms / 1000, _cpu_s(svc.pid)))
                except (OSError, RuntimeError, ValueError, IndexError):
                    pass
            if m is not None and m.get_type() == "MISSION_CURRENT" and m.seq == n_items - 1 \
                    and getattr(m, "mission_state", 0) in (4, 5):  # finished or paused at the end: again
                ctl.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 1, 0, 0, 0, 0, 0, 0)
                restarts += 1
        rc = svc.wait(30)
    finally:
        if svc.poll() is None:
            svc.send_signal(signal.SIGTERM)
            svc.wait(30)
        if logger is not None:
            try:
                logger.wait(60)
            except subprocess.TimeoutExpired:
                logger.send_signal(signal.SIGTERM)
                logger.wait(30)
        for d in (gcs, api):
            d.stop_flag.set()
        ctl.close()
    return dict(rc=rc, rss=rss, cpu=cpu, clock=api.clock, gcs=gcs, api=api, log=log.read_text(), out=out,
                meta=json.loads(logpath.with_name(logpath.name + ".meta.json").read_text()), restarts=restarts,
                logger_rc=logger.returncode, logger_out=logger.stdout.read())


def _window_rtfs(clock: list[tuple[float, float]], window_s: float | None = None) -> list[float]:
    """Real-time factors over consecutive wall windows (default: an eighth of the run, so a
    faster service still gives enough windows to compare the first and last quarters)."""
    if window_s is None:
        span = clock[-1][0] - clock[0][0] if len(clock) > 1 else 0.0
        window_s = max(0.1, span / 8)
    out, i = [], 0
    for j in range(1, len(clock)):
        if clock[j][0] - clock[i][0] >= window_s:
            out.append((clock[j][1] - clock[i][1]) / (clock[j][0] - clock[i][0]))
            i = j
    return out


def _cpu_per_sim_s(cpu: list[tuple[float, float]], parts: int = 8) -> list[float]:
    """Service CPU seconds per simulated second over consecutive eighths of the simulated span."""
    cpu = [c for c in cpu if c[0] > 0]
    if len(cpu) < 2:
        return []
    t0, t1 = cpu[0][0], cpu[-1][0]
    step = (t1 - t0) / parts
    out, i = [], 0
    for j in range(1, len(cpu)):
        if cpu[j][0] - cpu[i][0] >= step > 0:
            out.append((cpu[j][1] - cpu[i][1]) / (cpu[j][0] - cpu[i][0]))
            i = j
    return out


def check(res: dict, sim_s: float, cpu_ratio: float) -> str:
    assert res["rc"] == 0, res["log"][-2000:]
    assert "Traceback" not in res["log"] and "Internal error" not in res["log"], res["log"][-3000:]
    # memory
    rss = res["rss"]
    assert len(rss) >= 5, rss
    warm = rss[len(rss) // 5][1]
    peak_end = max(v for _, v in rss[-max(1, len(rss) // 10):])
    growth = (peak_end - warm) / warm
    # work per simulated second, first quarter vs last quarter of the run (CPU time: see the module doc)
    work = _cpu_per_sim_s(res["cpu"])
    assert len(work) >= 4, res["cpu"]
    q = max(1, len(work) // 4)
    cpu_first, cpu_last = statistics.median(work[:q]), statistics.median(work[-q:])
    # real-time factor, reported only (wall time measures the machine's load as much as the service)
    rtfs = _window_rtfs(res["clock"]) or [math.nan]
    qr = max(1, len(rtfs) // 4)
    rtf_first, rtf_last = statistics.median(rtfs[:qr]), statistics.median(rtfs[-qr:])
    # gaps: the logger's and the state table's
    meta = res["meta"]
    expected = int(sim_s * STATE_HZ)
    table = pacsv.read_csv(res["out"] / "state.csv")
    t = table.column("t_s").to_numpy()
    steps = set((abs(t[1:] - t[:-1] - 0.02) < 1e-9).tolist())
    summary = (f"{sim_s:.0f} s sim: RSS {warm / 1024:.1f} -> {peak_end / 1024:.1f} MB ({growth * 100:+.2f}%), "
               f"CPU {cpu_first * 1000:.1f} ms per simulated s first quarter, {cpu_last * 1000:.1f} ms last "
               f"quarter (real-time factor {rtf_first:.0f}x, {rtf_last:.0f}x); logger "
               f"{meta['samples_written']} samples of {expected} published (joined at seq "
               f"{meta['state']['1']['first_seq']}), {meta['missing_by_sequence']} missing after joining; "
               f"state table {len(t)} rows, gaps: {steps != {True}}; links drained {res['gcs'].datagrams} + "
               f"{res['api'].datagrams} datagrams; circle restarted {res['restarts']}x")
    print("\nsoak:", summary)
    assert growth < 0.05, summary
    assert cpu_last <= cpu_ratio * cpu_first, summary
    assert meta["missing_by_sequence"] == 0, (summary, meta)
    # contiguous from the first sample the logger got to the last one the service published;
    # what precedes first_seq went out before the logger's session had joined (not a gap)
    st = meta["state"]["1"]
    assert st["received"] == st["last_seq"] - st["first_seq"] + 1 and st["duplicates"] == 0, st
    assert abs(st["last_seq"] + 1 - expected) <= 2, (summary, st)
    assert meta["samples_written"] == st["received"], meta
    assert steps == {True} and abs(t[-1] - sim_s) <= 0.02 + 1e-9, summary
    assert res["restarts"] >= 1, summary
    return summary


def test_soak_fifteen_minutes(tmp_path):
    # 15 simulated minutes (~15 s at --speedup max), not 5: after 5 the allocator has not yet
    # settled (RSS +4.4 to +7.9 % from the first 20 % to the end, on main and on the commit before;
    # 900 s: +0.53 %, 1800 s: +0.11 %, 2026-12-15): growth that stops is warm-up, not a leak
    sim_s = float(os.environ.get("TILTROTOR_SOAK_S", 900))
    check(soak(tmp_path, sim_s), sim_s, cpu_ratio=2.0)


@pytest.mark.slow
@pytest.mark.timeout(3 * 3600)
def test_soak_one_hour(tmp_path, request):
    if "slow" not in (request.config.getoption("markexpr") or ""):  # nothing else deselects @slow
        pytest.skip("the hour-long soak runs only when asked: pytest -m slow tests/hardening/test_soak.py")
    check(soak(tmp_path, 3600.0), 3600.0, cpu_ratio=1.2)
