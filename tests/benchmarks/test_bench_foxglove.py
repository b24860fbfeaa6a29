"""The CPU that ``run --foxglove`` adds at ``--speedup 1`` (issue 13).  Not part of the
default run:

    .venv/bin/python -m pytest -s tests/benchmarks/test_bench_foxglove.py

The same service (landed at home, --no-zenoh, the API link only) runs S simulated seconds at
--speedup 1 without and with --foxglove, and with a Foxglove WebSocket client subscribed to
every channel (so the scene is encoded and sent, not only built).  The service's CPU time
(user + system, from wait4) is compared; the figure printed is the added share of one core.
The machine is shared: the figure is the median of the pairs."""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import threading
import time

from support.foxglove_ws import messages, open_client
from support.net import free_port
from support.service import ROOT

SIM_S = 15
PAIRS = 2


def _client(port: int, stop: threading.Event, counts: list[int]) -> None:
    deadline = time.monotonic() + 60
    while not stop.is_set() and time.monotonic() < deadline:
        try:
            with open_client(port, open_timeout_s=5) as ws:
                for ch, _, _ in messages(ws, stop=stop.is_set):
                    counts[0] += ch is not None
                return
        except (OSError, Exception):
            time.sleep(0.2)


def _cpu_s(extra: list[str]) -> tuple[float, int]:
    port = free_port()
    cmd = [sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--speedup", "1", "--duration", str(SIM_S),
           "--no-zenoh", "--no-default-links", "--mavlink", f"api@udpout:127.0.0.1:{free_port()}",
           "--state-rate", "0", "--out", f"/tmp/bench-foxglove-{os.getpid()}", "--overwrite"]
    if extra:
        cmd += ["--foxglove", str(port)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    stop, counts = threading.Event(), [0]
    t = threading.Thread(target=_client, args=(port, stop, counts), daemon=True) if extra else None
    if t:
        t.start()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    stop.set()
    if t:
        t.join(10)
    assert proc.returncode == 0
    return usage.ru_utime + usage.ru_stime, counts[0]


def test_cpu_added_by_run_foxglove_at_speedup_1():
    added = []
    for _ in range(PAIRS):
        base, _ = _cpu_s([])
        with_view, messages = _cpu_s(["--foxglove"])
        assert messages > SIM_S * 25, f"the client received only {messages} messages"
        added.append((with_view - base) / SIM_S)
        print(f"\nrun --speedup 1, {SIM_S} s: CPU {base:.2f} s without, {with_view:.2f} s with --foxglove "
              f"and a subscribed client ({messages} messages received)")
    print(f"run --foxglove at --speedup 1 adds {100 * statistics.median(added):.1f} % of one core "
          f"(median of {PAIRS}; 25 scenes/s)")
