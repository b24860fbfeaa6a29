"""Issue 5, Zenoh router churn: the router goes away and comes back.  The service (joined to the
router with --zenoh-connect) keeps flying and reconnects; a subscriber on the router sees the
state stream resume, with the outage visible as a jump in ``seq`` (counted, not hidden)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import zenoh
from pymavlink import mavutil

from support.mavlink_client import Client
from support.service import ROOT
from support.net import free_port
from support.pilot import arm_and_takeoff

M = mavutil.mavlink
ROUTER = """
import sys, time, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"router"')
c.insert_json5("listen/endpoints", '["tcp/127.0.0.1:%s"]' % sys.argv[1])
c.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(c)
print("router up", flush=True)
while True:
    time.sleep(1)
"""


def _router(port: int) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", ROUTER, str(port)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "router up"
    return p


class Subscriber:
    def __init__(self, port: int):
        c = zenoh.Config()
        c.insert_json5("mode", '"client"')
        c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        c.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(c)
        self.lock = threading.Lock()
        self.seqs: list[tuple[float, int]] = []
        self.sub = self.session.declare_subscriber("tiltrotor/1/state", self._on)

    def _on(self, sample) -> None:
        seq = json.loads(sample.payload.to_bytes())["seq"]
        with self.lock:
            self.seqs.append((time.monotonic(), seq))

    def since(self, t: float) -> list[int]:
        with self.lock:
            return [s for w, s in self.seqs if w >= t]

    def close(self) -> None:
        self.session.close()


def test_router_goes_away_and_comes_back(tmp_path):
    port = free_port()
    router = _router(port)
    client = Client()
    cmd = [sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--no-default-links", "--speedup", "5",
           "--mavlink", f"api@udpout:127.0.0.1:{client.port}", "--out", str(tmp_path / "run"),
           "--zenoh-connect", f"tcp/127.0.0.1:{port}"]
    log_path = tmp_path / "service.log"
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=open(log_path, "w"), stderr=subprocess.STDOUT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    sub = Subscriber(port)
    c = client
    try:
        c.wait_type("HEARTBEAT", 20)
        arm_and_takeoff(c, 3.0)
        t0 = time.monotonic()
        time.sleep(1.0)
        before = sub.since(t0)
        assert len(before) > 100, len(before)  # 50 Hz sim x 5 = 250/s
        # the router goes away
        router.send_signal(signal.SIGKILL)
        router.wait(10)
        t_gone = time.monotonic()
        c.wait_sim(c.t_ms + 10_000, 30)  # 10 s of flight without a router
        assert c.armed() and abs(c.last["LOCAL_POSITION_NED"].z + 3.0) < 0.05
        during = sub.since(t_gone + 0.5)
        # ... and comes back on the same port
        router = _router(port)
        t_back = time.monotonic()
        end = t_back + 30
        while time.monotonic() < end and len(sub.since(t_back)) < 100:
            time.sleep(0.2)
        after = sub.since(t_back)
        reconnect_s = None
        if after:
            with sub.lock:
                reconnect_s = next(w for w, s in sub.seqs if w >= t_back) - t_back
        assert len(after) >= 100, f"no state samples {time.monotonic() - t_back:.0f} s after the router returned"
        assert after[0] > before[-1] and all(b == a + 1 for a, b in zip(after, after[1:]))
        jump = after[0] - before[-1] - 1
        assert c.armed() and abs(c.last["LOCAL_POSITION_NED"].z + 3.0) < 0.05
        log = log_path.read_text()
        assert "Traceback" not in log and "Internal error" not in log, log[-3000:]
        print(f"\nzenoh router churn: {len(before)} samples before, {len(during)} during the outage, stream back "
              f"{reconnect_s:.1f} s after the router, seq jump {jump} (the outage, counted); flew on at 3 m")
    finally:
        sub.close()
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
        client.close()
        if router.poll() is None:
            router.send_signal(signal.SIGKILL)
            router.wait(10)
