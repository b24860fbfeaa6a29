"""A scripted mission fails clearly: no vehicle, arming refused by the real service, bad input.
Each exits non-zero with one line that says why. "Within a bounded time" is held by the subprocess
timeout (run_mission raises TimeoutExpired when a script hangs), not by a wall-clock assertion: a
timed assertion fails on a loaded machine without the script being wrong."""

from __future__ import annotations

import json
import signal
import subprocess
import time

from support.net import free_udp_port
from support.service import SITL, STARTUP_TIMEOUT_S, run_mission


def mission(script: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return run_mission(script, *args, timeout=timeout)


def test_no_vehicle_fails_within_the_connect_timeout():
    url = f"udpin:127.0.0.1:{free_udp_port()}"
    for script in ("circle.py", "waypoints.py", "hover_step.py"):
        extra = ["--wp", "5,0,3"] if script == "waypoints.py" else []
        r = mission(script, "--url", url, "--connect-timeout", "1.5", *extra)
        assert r.returncode == 1
        assert r.stderr.strip().splitlines() == [f"mission failed: no vehicle: no HEARTBEAT from an autopilot "
                                                 f"on {url} within 1.5 s"]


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
        r = mission("circle.py", "--url", f"udpin:127.0.0.1:{api}", "--connect-timeout", "30")
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "armed\n" not in r.stdout
    line = r.stderr.strip()
    assert line.startswith("mission failed: arming refused (DENIED): Arming denied: gait gait2 cannot hover")


def test_bad_arguments_and_bad_plan(tmp_path):
    r = mission("circle.py", "--laps", "0")
    assert r.returncode == 2 and "--laps" in r.stderr
    r = mission("waypoints.py", "--wp", "1,2")
    assert r.returncode == 2 and "NORTH,EAST,ALT" in r.stderr
    plan = tmp_path / "survey.plan"
    plan.write_text(json.dumps({"fileType": "Plan", "mission": {"items": [{"type": "ComplexItem"}]}}))
    r = mission("waypoints.py", "--plan", str(plan), "--url", f"udpin:127.0.0.1:{free_udp_port()}")
    assert r.returncode == 2 and "item 0 is a 'ComplexItem'" in r.stderr
    for script in ("circle.py", "waypoints.py", "hover_step.py"):
        r = mission(script, "--help")
        assert r.returncode == 0 and "--url" in r.stdout and "udpin:127.0.0.1:14540" in r.stdout
