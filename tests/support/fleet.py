"""The real ``run --count`` as a subprocess, and a client where PX4's API port of an instance sends
(tests/integration/test_fleet.py, test_fleet_zenoh.py)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys

import pytest
from pymavlink import mavutil

from support.mavlink_client import Client
from support.service import ROOT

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
