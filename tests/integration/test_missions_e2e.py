"""End to end: the real service (``tiltrotor-sitl run`` at --speedup 5), the mission scripts
over real UDP with pymavlink, ``tiltrotor-sitl log`` over Zenoh, and ``analyze``.

The service and the logger reach each other through a Zenoh router: a Python session in
"router" mode on a free loopback port, held by this test process (the fleet set-up).
One service process serves the whole module (lean CI); tests run in file order:
circle + log + analyze, then the other missions, then queryables and liveliness, which
stop the service last."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import zenoh

from tiltrotor_sitl.telemetry import zenoh_config as zc
from support.logger_harness import wait_meta
from support.net import free_port
from support.service import SITL, STARTUP_TIMEOUT_S, run_mission

BIN = Path(sys.executable).parent
#: a speed-up a Python script streaming setpoints sustains on a loaded 2-core machine (beside two
#: CPU burners): COM_OF_LOSS_T (1 s of vehicle time) is 200 ms of wall time here; at 10x it was
#: 100 ms, and the script (a user's, in its own process, parsing the API link) can be off the CPU
#: that long; the scripts cannot hand their stream to the harness's streamer process
SPEEDUP = "5"
#: the scripts' wall-clock wait for the first HEARTBEAT: generous (a loaded machine), still bounded
CONNECT = ("--connect-timeout", "60")
LAP_S = 2 * math.pi / 0.1


def start_service(tmp: Path, *zenoh_args: str) -> tuple[subprocess.Popen, int]:
    """The service with its API link on a free UDP port (Zenoh as ``zenoh_args`` say)."""
    api = free_port(socket.SOCK_DGRAM)
    proc = subprocess.Popen(
        [SITL, "run", "--speedup", SPEEDUP, "--no-default-links", "--mavlink", f"api@udpout:127.0.0.1:{api}",
         "--out", str(tmp / "run"), *zenoh_args],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp)
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            raise RuntimeError(f"service exited with {proc.returncode}")
        if line.startswith("MAVLink"):
            break
    os.set_blocking(proc.stdout.fileno(), False)
    return proc, api


def stop(proc: subprocess.Popen, sig=signal.SIGTERM, timeout=20) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("e2e")
    zport = free_port()
    router = zenoh.open(zc.build_config(mode="router", listen=[f"tcp/127.0.0.1:{zport}"]))
    proc, api = start_service(tmp, "--zenoh-connect", f"tcp/127.0.0.1:{zport}")
    yield {"proc": proc, "api": api, "zenoh": zport, "tmp": tmp, "url": f"udpin:127.0.0.1:{api}",
           "router": router}
    stop(proc)
    router.close()


@pytest.fixture(scope="module")
def circle_flight(service):
    """circle.py flies two laps while ``log`` records the state over Zenoh."""
    tmp = service["tmp"]
    log_path = tmp / "flight.parquet"
    logger = subprocess.Popen([SITL, "log", "--zenoh-connect", f"tcp/127.0.0.1:{service['zenoh']}",
                               "--out", str(log_path), "--quiet"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # the logger records before the flight starts: its sidecar counts the hovering vehicle's
    # samples (not a fixed sleep: on a loaded machine the logger's start can take many seconds)
    wait_meta(log_path, lambda m: m["samples_written"] > 0, timeout_s=STARTUP_TIMEOUT_S, proc=logger)
    flown = run_mission("circle.py", "--url", service["url"], *CONNECT, "--laps", "2", "--max-rms-m", "0.05")
    rc = stop(logger)
    out, err = logger.communicate()
    return {"mission": flown, "log": log_path, "logger_rc": rc, "logger_out": out + err}


def test_circle_mission_flies_two_laps_within_5_cm(circle_flight):
    r = circle_flight["mission"]
    assert r.returncode == 0, r.stdout + r.stderr
    laps = re.findall(r"^  lap (\d): RMS ([\d.]+) cm, max ([\d.]+) cm", r.stdout, re.M)
    assert [n for n, _, _ in laps] == ["1", "2"]
    assert float(laps[-1][1]) <= 5.0
    for step in ("connected", "healthy", "armed", "mode OFFBOARD", "landed", "disarmed", "mission complete"):
        assert step in r.stdout


def test_log_has_every_sample_without_gaps(circle_flight):
    assert circle_flight["logger_rc"] == 0, circle_flight["logger_out"]
    assert "0 missing by sequence in 0 gap(s)" in circle_flight["logger_out"]
    table = pq.read_table(circle_flight["log"]).to_pydict()
    seq, t_us = np.array(table["seq"]), np.array(table["t_us"])
    # contiguous sequence numbers, and one sample per 20 ms of simulation time (50 Hz)
    assert np.array_equal(seq, np.arange(seq[0], seq[0] + seq.size))
    assert np.all(np.diff(t_us) == 20_000)
    assert seq.size == (t_us[-1] - t_us[0]) // 20_000 + 1
    assert seq.size > 2 * LAP_S * 50  # the whole flight, two laps and more
    meta = json.loads(circle_flight["log"].with_name("flight.parquet.meta.json").read_text())
    assert meta["status"] == "stopped by SIGTERM" and meta["missing_by_sequence"] == 0
    assert meta["samples_written"] == seq.size
    events = [json.loads(x) for x in circle_flight["log"].with_name("flight.parquet.events.jsonl").read_text().splitlines()]
    assert any(e.get("mode") == "OFFBOARD" for e in events)


def test_last_lap_rms_in_the_log_and_analyze_reproduces_it(circle_flight, tmp_path):
    table = pq.read_table(circle_flight["log"]).to_pydict()
    # independently of analyze: the OFFBOARD stretch, laps from when the circle starts moving
    mode = np.array(table["mode"])
    idx = np.flatnonzero(mode == "OFFBOARD")
    t = np.array(table["t_s"])[idx]
    err = np.array(table["err_m"])[idx]
    v_ref = np.hypot(np.array(table["ref_vx_m_s"])[idx], np.array(table["ref_vy_m_s"])[idx])
    t = t - t[np.argmax(v_ref > 0.25)]
    last = (t >= LAP_S) & (t < 2 * LAP_S)
    rms_last = float(np.sqrt(np.mean(err[last] ** 2)))
    assert rms_last <= 0.05

    out = tmp_path / "analysis"
    r = subprocess.run([SITL, "analyze", str(circle_flight["log"]), "--out", str(out)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    tr = summary["tracking"]
    assert summary["lap_s"] == pytest.approx(LAP_S, rel=1e-3)
    assert tr["laps_complete"] == 2
    assert tr["last_lap_rms_m"] == pytest.approx(rms_last, rel=0.02)
    assert summary["log_meta"]["missing_by_sequence"] == 0
    for plot in ("trajectory", "error", "rotor_speeds", "tilts", "decoupling_margin", "lap_rms"):
        png = out / f"{plot}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_waypoint_mission_reports_each_item(service, tmp_path):
    plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 5, "hoverSpeed": 2,
                        "plannedHomePosition": [47.397742, 8.545594, 488],
                        "items": [
                            {"type": "SimpleItem", "command": 22, "frame": 3, "autoContinue": True,
                             "doJumpId": 1, "params": [0, 0, 0, None, 47.397742, 8.545594, 3]},
                            {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
                             "doJumpId": 2, "params": [0, 0.5, 0, None, 47.397787, 8.545594, 3]},
                            {"type": "SimpleItem", "command": 21, "frame": 3, "autoContinue": True,
                             "doJumpId": 3, "params": [0, 0, 0, None, 47.397787, 8.545594, 0]}]},
            "geoFence": {"circles": [], "polygons": [], "version": 2}, "rallyPoints": {"points": [], "version": 2}}
    path = tmp_path / "short.plan"
    path.write_text(json.dumps(plan))
    r = run_mission("waypoints.py", "--url", service["url"], *CONNECT, "--plan", str(path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.findall(r"reached item (\d)/3", r.stdout) == ["1", "2", "3"]
    assert "landed and disarmed" in r.stdout


def test_qgc_plan_with_do_items_in_frame_mission_ending_in_rtl_is_flown(service):
    """A plan as QGroundControl writes it (tests/data/qgc-example-mission.plan): DO_CHANGE_SPEED,
    camera trigger distance and a gimbal item in MAV_FRAME_MISSION, yaw null (NaN), a fence and a
    rally point (not flown by this script), and RTL last, also in frame 2 (issue 9)."""
    path = Path(__file__).parent.parent / "data" / "qgc-example-mission.plan"
    n = len(json.loads(path.read_text())["mission"]["items"])
    r = run_mission("waypoints.py", "--url", service["url"], *CONNECT, "--plan", str(path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.findall(rf"reached item (\d+)/{n}", r.stdout) == [str(i) for i in range(1, n + 1)], r.stdout
    assert "landed and disarmed" in r.stdout


def test_hover_step_reports_rise_and_overshoot(service):
    r = run_mission("hover_step.py", "--url", service["url"], *CONNECT, "--axes", "z", "--settle-s", "4")
    assert r.returncode == 0, r.stdout + r.stderr
    m = re.search(r"step z: rise ([\d.]+) s \(10-90 %\), overshoot ([\d.]+) %", r.stdout)
    assert m and 0.0 < float(m.group(1)) < 4.0 and float(m.group(2)) < 50.0


def test_params_query_matches_mavlink_and_token_goes_with_the_service(service):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(service["url"], source_system=250)
    try:
        hb = conn.wait_heartbeat(timeout=10)
        assert hb is not None
        conn.mav.param_request_list_send(1, 1)
        first = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=10)
        n_mavlink = first.param_count
    finally:
        conn.close()
    session = service["router"]  # the fleet's view: the router sees vehicles come and go
    if True:
        replies = [r.ok for r in session.get("tiltrotor/1/params/**", timeout=5) if r.ok]
        names = {json.loads(s.payload.to_bytes())["name"] for s in replies}
        assert len(names) == n_mavlink and first.param_id in names
        alive = lambda: [str(r.ok.key_expr) for r in session.liveliness().get("tiltrotor/*/alive", timeout=2) if r.ok]
        assert alive() == ["tiltrotor/1/alive"]
        assert stop(service["proc"]) == 0
        deadline = time.monotonic() + 10
        while alive() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert alive() == []
