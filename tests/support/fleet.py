"""The real ``run --count`` as a subprocess, and a client where PX4's API port of an instance sends
(tests/integration/test_fleet*.py), a router's view of the fleet, and a log's sequence check."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest
import zenoh
from pymavlink import mavutil

from support.mavlink_client import Client
from support.service import ROOT, STARTUP_TIMEOUT_S
from tiltrotor_sitl.telemetry import zenoh_config as zc

SPEEDUP = 4


def client_on(port: int) -> Client:
    c = Client()
    c.conn.close()
    try:
        c.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, dialect="common")
    except OSError:
        pytest.skip(f"UDP port {port} (PX4's API port of a fleet instance) is taken on this machine")
    c.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
    return c


class Fleet:
    """``run --count`` (or any ``run``) in a subprocess; ``stop()`` sends Ctrl-C and waits."""

    def __init__(self, tmp, *args: str, name: str = "fleet"):
        self.log_path = tmp / f"{name}.log"
        self.out = tmp / name
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--speedup", str(SPEEDUP), "--out", str(self.out),
             *args], cwd=ROOT, stdout=open(self.log_path, "w"), stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def log(self) -> str:
        return self.log_path.read_text()

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode


def wait_alive(endpoint: str, sysids: set[int]) -> None:
    """Wait until every vehicle's liveliness token ``tiltrotor/<sysid>/alive`` is visible from ``endpoint``
    (a router; wall-bounded like every start-up)."""
    s = zenoh.open(zc.build_config(mode="client", connect=[endpoint]))
    try:
        end, seen = time.monotonic() + STARTUP_TIMEOUT_S, set()
        while time.monotonic() < end:
            seen = {int(str(r.ok.key_expr).split("/")[1]) for r in s.liveliness().get("tiltrotor/*/alive", timeout=2)
                    if r.ok is not None}
            if sysids <= seen:
                return
            time.sleep(0.5)
        raise AssertionError(f"liveliness tokens of {sorted(seen)} only, wanted {sorted(sysids)}")
    finally:
        s.close()


def seqs_by_sysid(table: dict) -> dict[int, list[int]]:
    """A log's state sequence numbers per vehicle, sorted; asserts none has a gap."""
    by_sysid: dict[int, list[int]] = {}
    for sysid, seq in zip(table["sysid"], table["seq"]):
        by_sysid.setdefault(sysid, []).append(seq)
    for sysid, seqs in by_sysid.items():
        seqs.sort()
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), (sysid, len(seqs), seqs[:3], seqs[-3:])
    return by_sysid
