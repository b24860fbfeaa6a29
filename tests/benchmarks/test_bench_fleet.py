"""Benchmark of ``run --count N`` at ``--speedup 1`` (issue 12 "Fleet at --speedup 1", issue 14 item 5).
Not part of the default run:

    .venv/bin/python -m pytest -s tests/benchmarks/test_bench_fleet.py

For each layout (one process with one shared Zenoh session, one process with a session per vehicle,
one process per vehicle) and N = 1, 4, 8, 16 (and 32 for the default layout), the fleet runs landed with both default links, Zenoh
and the state table.  After every vehicle's first HEARTBEAT, a window of ``WINDOW_S`` wall seconds
measures:

* CPU per vehicle: the CPU time of the service's whole process tree (psutil: user + system, children
  included) over the window, divided by the window and by N (1.0 = one core);
* each vehicle's clock: simulated over wall time from the ``time_boot_ms`` of its messages (ATTITUDE, SYSTEM_TIME, ...) at the start
  and the end of the window; the fleet's slowest clock is printed.

Every figure is printed beside the same run's N = 1 baseline of that layout.  No timed assertion:
the test only checks that every vehicle was heard (the figures are for the README "Fleets").

The fleet runs at ``--instance 100`` (system ids 101..), so that it cannot mix with another service on
this machine; every API link of an instance above 9 sends to 14549 (PX4's scheme), where the
benchmark listens.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import psutil
from pymavlink import mavutil

from support.service import ROOT, STARTUP_TIMEOUT_S

BASE = 100
WINDOW_S = float(os.environ.get("FLEET_BENCH_WINDOW_S", "8"))
COUNTS = tuple(int(x) for x in os.environ.get("FLEET_BENCH_COUNTS", "1,4,8,16").split(","))
#: the default layout is also measured at this N (where one process's GIL, one core, starts to bind)
BIG_COUNT = int(os.environ.get("FLEET_BENCH_BIG", "32"))
LAYOUTS = {
    "1 process, shared Zenoh session": [],
    "1 process, a Zenoh session each": ["--zenoh-session", "each"],
    "a process per vehicle": ["--processes"],
}


def _tree_cpu_s(proc: psutil.Process) -> float:
    total = 0.0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.Error:
            pass
    return total


def _listen_clocks(sock: socket.socket, want: set[int], until: float, clocks: dict) -> None:
    """Read datagrams until ``until`` (wall); keep each sysid's latest (time_boot_ms, wall)."""
    mav = mavutil.mavlink.MAVLink(None)
    mav.robust_parsing = True
    while time.monotonic() < until:
        sock.settimeout(max(0.01, min(0.2, until - time.monotonic())))
        try:
            data = sock.recv(65535)
        except socket.timeout:
            continue
        wall = time.monotonic()
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:
            continue
        for m in msgs:
            if m.get_srcSystem() in want and hasattr(m, "time_boot_ms"):  # ATTITUDE, SYSTEM_TIME, ...
                clocks[m.get_srcSystem()] = (m.time_boot_ms, wall)


def _measure(tmp, n: int, extra: list[str]) -> tuple[float, float, int]:
    """(CPU per vehicle in cores, the slowest vehicle's clock ratio, vehicles heard)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 14549))
    want = set(range(BASE + 1, BASE + n + 1))
    cmd = [sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--count", str(n), "--instance", str(BASE),
           "--speedup", "1", "--out", str(tmp), *extra]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        clocks: dict[int, tuple[int, float]] = {}
        end = time.monotonic() + STARTUP_TIMEOUT_S
        while set(clocks) != want and time.monotonic() < end and proc.poll() is None:
            _listen_clocks(sock, want, time.monotonic() + 0.5, clocks)
        assert set(clocks) == want, f"heard {sorted(clocks)} of {sorted(want)}"
        _listen_clocks(sock, want, time.monotonic() + 1.0, clocks)  # past every start-up
        ps = psutil.Process(proc.pid)
        start = dict(clocks)
        cpu0, w0 = _tree_cpu_s(ps), time.monotonic()
        _listen_clocks(sock, want, w0 + WINDOW_S, clocks)
        cpu1, w1 = _tree_cpu_s(ps), time.monotonic()
        ratios = [(clocks[s][0] - start[s][0]) * 1e-3 / max(1e-9, clocks[s][1] - start[s][1]) for s in want]
        return (cpu1 - cpu0) / (w1 - w0) / n, min(ratios), len(clocks)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        sock.close()


def test_fleet_cpu_per_vehicle_at_speedup_1(tmp_path):
    rows = []
    for name, extra in LAYOUTS.items():
        base_cpu = None
        counts = COUNTS + ((BIG_COUNT,) if not extra and BIG_COUNT > max(COUNTS) else ())
        for n in counts:
            cpu, slowest, heard = _measure(tmp_path / f"{len(rows)}", n, extra)
            assert heard == n
            base_cpu = cpu if base_cpu is None else base_cpu
            rows.append((name, n, cpu, slowest, cpu / base_cpu))
            print(f"fleet {name:34s} N={n:3d}: {100 * cpu:5.2f}% of a core per vehicle "
                  f"({cpu / base_cpu:4.2f}x the N={COUNTS[0]} baseline {100 * base_cpu:5.2f}%), "
                  f"slowest clock {slowest:.4f}x, {1 / cpu:5.1f} vehicles per core", flush=True)
    assert rows
