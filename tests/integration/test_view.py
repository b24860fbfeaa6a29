"""``tiltrotor-sitl view`` (issue 13, live view): a real service (``run`` subprocess, Zenoh
peer on a free loopback port, scouting off), the view subprocess connected to it, and this
test's own Foxglove WebSocket client (``websockets``, see SUBPROTOCOL)
plus its own Zenoh session on the same vehicle.  The scene and transforms decoded with the
schemas the server advertises must carry the vehicle's alpha_i and position as Zenoh states
them at the same t_us, at the configured rate counted in vehicle time."""

from __future__ import annotations

import base64
import math
import os
import subprocess
import sys
import time

import orjson
import pytest
import zenoh

from support.foxglove_decode import Decoder
from support.foxglove_ws import SUBPROTOCOL, messages, open_client
from support.net import free_port
from support.service import ROOT, STARTUP_TIMEOUT_S
from tiltrotor_sitl.telemetry import zenoh_config as zc
from tiltrotor_sitl.telemetry.scene import tilt_from_orientation

RATE_HZ = 10.0
SCENES = 30


def _spawn(*args, log):
    return subprocess.Popen([sys.executable, "-m", "tiltrotor_sitl.cli", *args], cwd=ROOT, stdout=log,
                            stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _stop(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def _wait_for_line(log, line: str, *procs) -> None:
    """Wait (bounded: STARTUP_TIMEOUT_S) until ``log`` holds ``line``, while every process lives."""
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while line not in log.read_text():
        assert all(p.poll() is None for p in procs), [p.args[3:5] for p in procs if p.poll() is not None] + [
            log.read_text()[-2000:], *(f.read_text()[-2000:] for f in log.parent.glob("*.log") if f != log)]
        assert time.monotonic() < deadline, f"{line!r} never appeared in {log.name}"
        time.sleep(0.1)


@pytest.fixture()
def service_and_view(tmp_path):
    zport, wsport = free_port(), free_port()
    svc_log, view_log = open(tmp_path / "svc.log", "w"), open(tmp_path / "view.log", "w")
    svc = _spawn("run", "--speedup", "2", "--no-default-links", "--mavlink", f"api@udpout:127.0.0.1:{free_port()}",
                 "--zenoh-listen", f"tcp/127.0.0.1:{zport}", "--out", str(tmp_path / "run"), log=svc_log)
    view = None
    try:
        # the view connects once: start it only when the service's Zenoh listener is open (the service
        # says "vehicle sysid" after its sinks are built; a loaded machine can take a minute to get there)
        _wait_for_line(tmp_path / "svc.log", "tiltrotor-sitl: vehicle sysid", svc)
        view = _spawn("view", "--zenoh-connect", f"tcp/127.0.0.1:{zport}", "--port", str(wsport), "--sysid", "1",
                      "--rate-hz", str(RATE_HZ), log=view_log)
        _wait_for_line(tmp_path / "view.log", "view: ws://", view, svc)
        yield zport, wsport
    finally:
        for p in (view, svc):
            if p is not None:
                _stop(p)
        svc_log.close()
        view_log.close()


def test_view_sends_the_vehicles_tilts_and_pose_at_the_configured_rate(service_and_view):
    zport, wsport = service_and_view
    states: dict[int, dict] = {}
    session = zenoh.open(zc.build_config(mode="client", connect=[f"tcp/127.0.0.1:{zport}"]))
    sub = session.declare_subscriber("tiltrotor/1/state",
                                     lambda s: states.__setitem__((d := orjson.loads(s.payload.to_bytes()))["t_us"], d))
    try:
        channels, got = collect(wsport, ("/scene", "/tf"), SCENES)
    finally:
        sub.undeclare()
        session.close()
    assert {ch["schemaName"] for ch in channels.values() if ch["topic"] in ("/scene", "/tf")} == {
        "foxglove.SceneUpdate", "foxglove.FrameTransform"}
    check_scenes(got["/scene"], got["/tf"], states)


def test_run_foxglove_serves_the_view_in_process(tmp_path):
    """``run --foxglove PORT --no-zenoh``: the same channels from the service itself; the
    scene against the state channel the same server sends (an in-process view has no Zenoh)."""
    wsport = free_port()
    log = open(tmp_path / "svc.log", "w")
    svc = _spawn("run", "--speedup", "2", "--no-zenoh", "--no-default-links", "--mavlink",
                 f"api@udpout:127.0.0.1:{free_port()}", "--foxglove", str(wsport), "--foxglove-rate-hz",
                 str(RATE_HZ), "--out", str(tmp_path / "run"), log=log)
    try:
        deadline = time.monotonic() + 120
        while "foxglove: ws://" not in (tmp_path / "svc.log").read_text():
            assert svc.poll() is None and time.monotonic() < deadline, (tmp_path / "svc.log").read_text()[-2000:]
            time.sleep(0.1)
        channels, got = collect(wsport, ("/scene", "/tf", "/vehicle/1/state"), SCENES)
    finally:
        _stop(svc)
        log.close()
    states = {t: m for t, m in got["/vehicle/1/state"]}
    assert {ch["topic"] for ch in channels.values()} >= {"/scene", "/tf", "/vehicle/1/state", "/status"}
    check_scenes(got["/scene"], got["/tf"], states)


def collect(wsport: int, topics: tuple[str, ...], n_scenes: int) -> tuple[dict, dict[str, list]]:
    """Subscribe to ``topics`` over the Foxglove WebSocket protocol and decode until n_scenes
    /scene messages arrived: (channels advertised, {topic: [(log t_us, message)]})."""
    dec, channels, got = Decoder(), {}, {t: [] for t in topics}

    def wanted(ch: dict) -> bool:
        channels[ch["id"]] = ch
        if ch["topic"] not in topics:
            return False
        if ch["encoding"] == "protobuf":
            dec.register(ch["schemaName"], ch["encoding"], base64.b64decode(ch["schema"]))
        return True

    with open_client(wsport, open_timeout_s=30) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        deadline = time.monotonic() + 180
        for ch, t_us, payload in messages(ws, wanted, recv_timeout_s=10,
                                          stop=lambda: len(got["/scene"]) >= n_scenes):
            assert time.monotonic() < deadline, f"{len(got['/scene'])} scenes, channels {channels}"
            if ch is not None:
                got[ch["topic"]].append((t_us, dec.decode(ch["schemaName"], ch["encoding"], payload)))
    return channels, got


def check_scenes(scenes, tfs, states: dict[int, dict]) -> None:
    """Tilts and pose against the vehicle's states of the same t_us; the rate in vehicle time."""
    matched = 0
    for t_us, m in scenes:
        air = next(e for e in m.entities if e.id == "vehicle1/airframe")
        assert air.timestamp.seconds * 1_000_000 + air.timestamp.nanos // 1000 == t_us
        st = states.get(t_us)
        if st is None:  # our own subscriber had not started yet
            continue
        matched += 1
        for i, c in enumerate(air.cylinders):
            q = c.pose.orientation
            alpha = tilt_from_orientation(i, {"x": q.x, "y": q.y, "z": q.z, "w": q.w})
            assert math.isclose(alpha, st[f"tilt{i + 1}_rad"], rel_tol=1e-12, abs_tol=1e-12), (i, alpha, st)
    assert matched >= len(scenes) // 2, f"only {matched} scenes had a state of the same t_us"
    assert any(abs(s[f"tilt{i}_rad"]) > 1e-3 for s in states.values() for i in range(1, 5))
    for t_us, tf in tfs:
        st = states.get(t_us)
        if st is not None:
            assert (tf.translation.x, tf.translation.y, tf.translation.z) == (st["x_m"], st["y_m"], st["z_m"])
            assert (tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z) == (st["qw"], st["qx"], st["qy"], st["qz"])
    # the rate, in the vehicle's time: one scene per 1/RATE_HZ of t_us, none missing, none extra
    ts = [t for t, _ in scenes]
    period_us = round(1e6 / RATE_HZ)
    assert all(b - a == period_us for a, b in zip(ts, ts[1:])), ts
