"""A real ``tiltrotor-sitl log`` subprocess against a real Zenoh sink on 127.0.0.1 (scouting
off), fed by a real Simulation; plus a way to publish anything else on the same keys.

Everything waits on events (the publisher's matching status, the logger's sidecar), with
generous bounds, never on wall-clock assertions."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

import orjson
import zenoh

from support.net import free_port
from tiltrotor_sitl.telemetry import zenoh_sink as zp
from tiltrotor_sitl.telemetry import zenoh_config as zc
from tiltrotor_sitl.service.sinks import VehicleStatus
from tiltrotor_sitl.core.sim import Simulation
from support.service import ROOT

STATUS = VehicleStatus(system_id=1, mode="OFFBOARD", armed=True, landed_state="IN_AIR", gait="gait1")
#: Zenoh puts that must not be dropped (the sink's own publisher uses DROP, as the service does)
BLOCK = zenoh.CongestionControl.BLOCK


class Vehicle:
    """A Zenoh sink (peer, listening on a free loopback port) publishing a real Simulation."""

    def __init__(self, state_hz: float = 1000, config: zenoh.Config | None = None, endpoint: str | None = None):
        """Default: a peer listening on a free port; else ``config`` (e.g. a client of a router at ``endpoint``)."""
        self.port = free_port()
        self.endpoint = endpoint or f"tcp/127.0.0.1:{self.port}"
        config = config or zc.build_config(mode="peer", listen=[self.endpoint])
        self.sink = zp.ZenohTelemetrySink(config, 1, state_hz=state_hz)
        self.sim = Simulation()
        self.published = 0

    @property
    def session(self) -> zenoh.Session:
        return self.sink.session

    def publish(self, n_steps: int) -> None:
        """n_steps of 1 ms, paced at 2 kHz (one state sample per step at state_hz=1000)."""
        t0 = time.perf_counter()
        for i in range(n_steps):
            self.sink.publish(self.sim.advance(1), STATUS)
            self.published += 1
            while time.perf_counter() < t0 + i * 5e-4:
                time.sleep(0.0001)

    def sample(self, seq: int, sysid: int = 1, **changes: Any) -> dict[str, Any]:
        """A valid state sample of the current snapshot with the given seq (and changes)."""
        d = orjson.loads(zp.encode_json(zp.state_sample(seq, self.sim.snapshot(), STATUS, sysid)))
        d.update(changes)
        return d

    def put(self, payload: bytes, sysid: int = 1, session: zenoh.Session | None = None) -> None:
        (session or self.session).put(f"tiltrotor/{sysid}/state", payload, congestion_control=BLOCK)

    def close(self) -> None:
        self.sink.close()


def start_logger(vehicle: Vehicle, out: Path, *extra: str, stdout=subprocess.PIPE) -> subprocess.Popen:
    """The logger as a subprocess; returns once its subscription reaches the vehicle."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "tiltrotor_sitl.cli", "log", "--zenoh-connect", vehicle.endpoint,
                             "--out", str(out), "--wait", "300", *extra], cwd=ROOT, env=env,
                            stdout=stdout, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not vehicle.sink._pub_state.matching_status.matching:
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"the logger did not subscribe: {proc.communicate()}")
        time.sleep(0.05)
    return proc


def meta_of(out: Path) -> dict[str, Any]:
    try:
        return json.loads(out.with_name(out.name + ".meta.json").read_text())
    except (OSError, ValueError):
        return {}


def wait_meta(out: Path, pred: Callable[[dict], bool], timeout_s: float = 60, proc=None) -> dict[str, Any]:
    """The logger's sidecar once ``pred`` holds (it is rewritten at every flush)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = meta_of(out)
        if m and pred(m):
            return m
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the logger ended: {proc.communicate()}")
        time.sleep(0.05)
    raise AssertionError(f"sidecar never satisfied the condition: {meta_of(out)}")


def kill_logger_after(vehicle: Vehicle, out: Path, samples: int = 500) -> dict[str, Any]:
    """What a crash leaves: a logger (flushing every 50 ms) SIGKILLed once ``samples`` published
    samples are accounted for; its last sidecar."""
    proc = start_logger(vehicle, out, "--flush-s", "0.05")
    vehicle.publish(samples)
    m = wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= samples, proc=proc)
    proc.kill()
    proc.wait(30)
    return m


def stop_logger(proc: subprocess.Popen, sig: int | None = signal.SIGTERM, timeout_s: float = 60) -> tuple[int, str, str]:
    """Signal it (unless ``sig`` is None: it was signalled already) and collect its output."""
    if sig is not None:
        proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=timeout_s)
    return proc.returncode, stdout or "", stderr


def stop_line(stdout: str) -> str:
    lines = [l for l in stdout.splitlines() if " samples written to " in l]
    assert len(lines) == 1, stdout
    return lines[0]


def read_table(out: Path) -> dict:
    """A log the logger wrote (Parquet or CSV, by suffix) as {column: values}."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    return pq.read_table(out).to_pydict() if out.suffix == ".parquet" else pacsv.read_csv(out).to_pydict()
