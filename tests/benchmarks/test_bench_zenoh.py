"""Zenoh publishing at default rates (state 50 Hz, gait 10 Hz): what it adds to the service's CPU.

Measured on the real service as users run it: ``tiltrotor-sitl run`` at --speedup 1 with
PX4's two links and their default streams (GCS and API profiles, on free ports), with
``--no-zenoh`` and with Zenoh (a subscriber attached through a router, so samples really go
out).  CPU is the process's user+system time over a 12 s window after start-up, summed over
all its threads (Zenoh's included) from /proc, median of 3 alternating runs.

The brief's bound "adds < 5 % CPU" is asserted as percentage points of one core; the
relative figure (against the service's own CPU) is printed as well.  Plus the per-call cost
of ``publish`` on real snapshots.

Run: .venv/bin/python -m pytest -s tests/benchmarks/test_bench_zenoh.py
"""

from __future__ import annotations

import os
import socket
import statistics
import subprocess
import time
from pathlib import Path

import zenoh

from tiltrotor_sitl.telemetry import zenoh_sink as zp
from tiltrotor_sitl.telemetry import zenoh_config as zc
from tiltrotor_sitl.service.sinks import VehicleStatus
from tiltrotor_sitl.core.sim import Simulation
from support.net import free_port
from support.service import SITL

WARM_S, WINDOW_S = 3.0, 12.0
TICK = os.sysconf("SC_CLK_TCK")


def process_cpu_s(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK  # utime + stime, all threads


def service_cpu_fraction(extra: list[str], tmp: Path) -> float:
    links = ["--no-default-links", "--mavlink", f"gcs@udpout:127.0.0.1:{free_port(socket.SOCK_DGRAM)}",
             "--mavlink", f"api@udpout:127.0.0.1:{free_port(socket.SOCK_DGRAM)}"]
    proc = subprocess.Popen([SITL, "run", "--speedup", "1", *links, "--out", str(tmp / "run"), *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(WARM_S)
        c0, t0 = process_cpu_s(proc.pid), time.monotonic()
        time.sleep(WINDOW_S)
        return (process_cpu_s(proc.pid) - c0) / (time.monotonic() - t0)
    finally:
        proc.terminate()
        proc.wait(20)


def test_zenoh_adds_under_5_percent_cpu(tmp_path):
    zport = free_port()
    router = zenoh.open(zc.build_config(mode="router", listen=[f"tcp/127.0.0.1:{zport}"]))
    sub = router.declare_subscriber("tiltrotor/**", zenoh.handlers.FifoChannel(1 << 16))
    received = 0
    costs: dict[str, list[float]] = {"no-zenoh": [], "zenoh": []}
    for _ in range(3):
        for name, extra in (("no-zenoh", ["--no-zenoh"]), ("zenoh", ["--zenoh-connect", f"tcp/127.0.0.1:{zport}"])):
            costs[name].append(service_cpu_fraction(extra, tmp_path))
            while sub.try_recv() is not None:
                received += 1
    router.close()
    base = statistics.median(costs["no-zenoh"])
    z = statistics.median(costs["zenoh"])
    print(f"\nservice at --speedup 1, both default links: {base * 100:.2f} % of a core without Zenoh, "
          f"{z * 100:.2f} % with (runs {[round(c * 100, 2) for c in costs['no-zenoh']]} / "
          f"{[round(c * 100, 2) for c in costs['zenoh']]}); Zenoh adds {(z - base) * 100:+.2f} points of a core "
          f"= {(z - base) / base * 100:+.1f} % of the service's own CPU ({received} samples reached the subscriber)")
    assert received > 3 * WINDOW_S * 50
    assert z - base < 0.05


def test_publish_call_cost(tmp_path):
    port = free_port()
    sink = zp.ZenohTelemetrySink(zc.build_config(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]), 1)
    client = zenoh.open(zc.build_config(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))
    client.declare_subscriber("tiltrotor/**", zenoh.handlers.RingChannel(16))
    time.sleep(0.3)
    sim = Simulation()
    status = VehicleStatus(system_id=1, mode="OFFBOARD", armed=True, landed_state="IN_AIR", gait="gait1",
                           params={f"P{i}": float(i) for i in range(80)})
    snaps = [sim.advance(20) for _ in range(2000)]  # one 50 Hz sample due per call
    t0 = time.perf_counter()
    for s in snaps:
        sink.publish(s, status)
    per_sample = (time.perf_counter() - t0) / len(snaps)
    sim2 = Simulation()
    idle = [sim2.advance(1) for _ in range(19)]  # calls on which nothing is due
    t0 = time.perf_counter()
    for _ in range(200):
        for s in idle:
            sink.publish(s, status)
    per_idle = (time.perf_counter() - t0) / (200 * len(idle))
    sink.close()
    client.close()
    print(f"\npublish(): {per_sample * 1e6:.1f} us per state sample (JSON via orjson), "
          f"{per_idle * 1e6:.2f} us per call with nothing due; at 50 Hz state + 10 Hz gait that is "
          f"{(50 * per_sample + 10 * per_sample) * 100:.3f} % of a core at --speedup 1")
