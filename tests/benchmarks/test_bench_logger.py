"""The logger keeps up with 1 kHz of state samples on loopback without gaps.

A sink in this process publishes real Simulation snapshots at 1 kHz of wall time
(--zenoh-state-hz 1000 at --speedup 1) for 20 s; ``tiltrotor-sitl log`` records them into
Parquet.  Prints the samples, the gaps, and the logger's CPU (from /proc); also a burst as
fast as the publisher can go, to show the margin.

Run: .venv/bin/python -m pytest -s tests/benchmarks/test_bench_logger.py
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pyarrow.parquet as pq

from tiltrotor_sitl.telemetry import zenoh_sink as zp
from tiltrotor_sitl.telemetry import zenoh_config as zc
from tiltrotor_sitl.service.sinks import VehicleStatus
from tiltrotor_sitl.core.sim import Simulation
from support.net import free_port
from support.service import SITL

TICK = os.sysconf("SC_CLK_TCK")
STATUS = VehicleStatus(system_id=1, mode="OFFBOARD", armed=True, landed_state="IN_AIR", gait="gait1")


def cpu_s(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / TICK


def record(tmp: Path, rate_hz: float | None, n: int) -> tuple[int, int, float, float]:
    port = free_port()
    sink = zp.ZenohTelemetrySink(zc.build_config(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]), 1, state_hz=1000)
    out = tmp / f"bench-{rate_hz}.parquet"
    proc = subprocess.Popen([SITL, "log", "--zenoh-connect", f"tcp/127.0.0.1:{port}", "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:  # the sink's session must close even when the run fails, or its threads hold pytest open
        while not sink._pub_state.matching_status.matching:
            time.sleep(0.05)
        sim = Simulation()
        snaps = [sim.advance(1) for _ in range(2000)]  # real snapshots, re-stamped below
        c0 = cpu_s(proc.pid)
        t0 = time.perf_counter()
        for i in range(n):
            s = snaps[i % len(snaps)]
            sink.publish(s._replace(t_us=(i + 1) * 1000), STATUS)
            if rate_hz:
                while time.perf_counter() < t0 + (i + 1) / rate_hz:
                    time.sleep(0.0002)
        wall = time.perf_counter() - t0
        time.sleep(1.0)
        used = cpu_s(proc.pid) - c0
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=30)
        sink.close()
    seq = pq.read_table(out, columns=["seq"]).column("seq").to_pylist()
    gaps = sum(1 for a, b in zip(seq, seq[1:]) if b != a + 1)
    return len(seq), gaps, used / wall, n / wall


def test_logger_keeps_up_with_1khz(tmp_path):
    n, gaps, cpu, rate = record(tmp_path, 1000.0, 20_000)
    print(f"\n1 kHz for 20 s: {n} of 20000 samples logged, {gaps} gaps, logger CPU {cpu * 100:.1f} % of a core")
    burst_n, burst_gaps, burst_cpu, burst_rate = record(tmp_path, None, 20_000)
    print(f"burst: {burst_n} of 20000 logged at {burst_rate:.0f} samples/s offered, {burst_gaps} gaps")
    assert n == 20_000 and gaps == 0
