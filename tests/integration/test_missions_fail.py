"""A scripted mission fails clearly: no vehicle, arming refused by the real service, bad input.
Each exits non-zero within a bounded time, with one line that says why."""

from __future__ import annotations

import json
import signal
import subprocess
import time

from support.net import free_udp_port
from support.service import SITL, STARTUP_TIMEOUT_S, run_mission


def mission(script: str, *args: str, timeout: float = 60) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    r = run_mission(script, *args, timeout=timeout)
    return r, time.monotonic() - t0


def test_no_vehicle_fails_within_the_connect_timeout():
    url = f"udpin:127.0.0.1:{free_udp_port()}"
    for script in ("circle.py", "waypoints.py", "hover_step.py"):
        extra = ["--wp", "5,0,3"] if script == "waypoints.py" else []
        r, wall = mission(script, "--url", url, "--connect-timeout", "1.5", *extra)
        assert r.returncode == 1
        assert r.stderr.strip().splitlines() == [f"mission failed: no vehicle: no HEARTBEAT from an autopilot "
                                                 f"on {url} within 1.5 s"]
        assert wall < 15


def test_arming_refused_by_the_service_says_why(tmp_path):
    # gait2 cannot hover under the sign-fixed saturation: the service's pre-arm check refuses it
    api = free_udp_port()
    log = tmp_path / "service.log"
    proc = subprocess.Popen([SITL, "run", "--gait", "gait2", "--speedup", "20", "--no-default-links",
                             "--mavlink", f"api@udpout:127.0.0.1:{api}", "--no-zenoh", "--out", str(tmp_path / "run")],
                            stdout=open(log, "w"), stderr=subprocess.STDOUT)
    try:
        # the script's time is measured from a running service (a loaded machine's service start,
        # a cold numba cache, is not the script's): wait for its links, bounded
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while "\nMAVLink " not in log.read_text():
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()[-2000:]
            time.sleep(0.1)
        r, wall = mission("circle.py", "--url", f"udpin:127.0.0.1:{api}", "--connect-timeout", "30")
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "armed\n" not in r.stdout
    line = r.stderr.strip()
    assert line.startswith("mission failed: arming refused (DENIED): Arming denied: gait gait2 cannot hover")
    assert wall < 40


def test_bad_arguments_and_bad_plan(tmp_path):
    r, _ = mission("circle.py", "--laps", "0")
    assert r.returncode == 2 and "--laps" in r.stderr
    r, _ = mission("waypoints.py", "--wp", "1,2")
    assert r.returncode == 2 and "NORTH,EAST,ALT" in r.stderr
    plan = tmp_path / "survey.plan"
    plan.write_text(json.dumps({"fileType": "Plan", "mission": {"items": [{"type": "ComplexItem"}]}}))
    r, wall = mission("waypoints.py", "--plan", str(plan), "--url", f"udpin:127.0.0.1:{free_udp_port()}")
    assert r.returncode == 2 and "item 0 is a 'ComplexItem'" in r.stderr and wall < 10
    for script in ("circle.py", "waypoints.py", "hover_step.py"):
        r, _ = mission(script, "--help")
        assert r.returncode == 0 and "--url" in r.stdout and "udpin:127.0.0.1:14540" in r.stdout
