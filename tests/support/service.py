"""The real service and the real CLI as subprocesses, for the integration and hardening tests.

``ServiceProc`` starts ``tiltrotor-sitl run`` with one api@udpout link to a ``Client``;
``wait_up()`` waits for its first HEARTBEAT and, if it never comes, stops the process before
raising, so a failed start never leaves a service running.  Every start-up wait is bounded by
``STARTUP_TIMEOUT_S``: generous, because a cold numba compile (the kernel changed since
``make`` warmed the cache) takes 10-20 s on an idle core and several times that on a loaded one.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from support.mavlink_client import Client

ROOT = Path(__file__).resolve().parents[2]
#: the console script of the venv the tests run in
SITL = str(Path(sys.executable).parent / "tiltrotor-sitl")
CLI = [sys.executable, "-m", "tiltrotor_sitl.cli"]
#: wall-clock bound on a service's start (first HEARTBEAT) and on a CLI call: see the module doc
STARTUP_TIMEOUT_S = 120.0


class ServiceProc:
    """``tiltrotor-sitl run`` in a subprocess, talking to one Client over an api@udpout link.
    A context manager: ``with ServiceProc(...).up() as svc:`` stops it whatever happens."""

    def __init__(self, tmp: Path, *args: str, speedup: float = 30, profile: str = "api", client: Client | None = None,
                 instance: int = 0, default_links: bool = False, python_args: tuple[str, ...] = ()):
        self.tmp = Path(tmp)
        self.tmp.mkdir(parents=True, exist_ok=True)
        self.client = client or Client()
        self.out = self.tmp / "run"
        self.log_path = self.tmp / "service.log"
        cmd = [sys.executable, *python_args, "-m", "tiltrotor_sitl.cli", "run", "--no-zenoh", "--speedup", str(speedup),
               "--mavlink", f"{profile}@udpout:127.0.0.1:{self.client.port}", "--out", str(self.out),
               "--instance", str(instance), *args]
        if not default_links:
            cmd.insert(4 + len(python_args), "--no-default-links")
        self.cmd = cmd
        self.started = time.time()
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=open(self.log_path, "w"), stderr=subprocess.STDOUT,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def up(self, timeout: float = STARTUP_TIMEOUT_S) -> "ServiceProc":
        """Wait for the vehicle's first HEARTBEAT on the client; stop the service if it never comes."""
        c = self.client
        end = time.monotonic() + timeout
        try:
            while not c.heartbeats:
                if not self.alive():
                    raise AssertionError(f"the service exited with {self.proc.returncode} before its first "
                                         f"HEARTBEAT:\n{self.log()[-3000:]}")
                if time.monotonic() > end:
                    raise AssertionError(f"no HEARTBEAT within {timeout} s of the start:\n{self.log()[-3000:]}")
                c.recv(0.5)
        except BaseException:
            self.close()
            raise
        return self

    def log(self) -> str:
        return self.log_path.read_text()

    def wait_log(self, *needles: str, timeout: float = STARTUP_TIMEOUT_S) -> str:
        """The log once it holds every needle (or the service has exited, or ``timeout`` wall
        seconds, a bound on a hang only).  The service's console is written by a thread of its own
        (service/console.py), so a line may reach the file after the MAVLink message it announces:
        a test that reads the log at once on a loaded machine can see it empty."""
        end = time.monotonic() + timeout
        while True:
            log = self.log()
            if all(n in log for n in needles) or not self.alive() or time.monotonic() > end:
                return log
            time.sleep(0.05)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig=signal.SIGTERM, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode

    def close(self) -> None:
        self.stop()
        self.client.close()

    def __enter__(self) -> "ServiceProc":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def keyed_service(tmp: Path, key: bytes, *args: str, **kw) -> ServiceProc:
    """A service signing with ``key`` (``--signing-key-file``, the key written to ``tmp``), up.
    Its unsigned HEARTBEATs reach the client before the client has the key."""
    tmp = Path(tmp)
    tmp.mkdir(parents=True, exist_ok=True)
    keyfile = tmp / "vehicle.key"
    keyfile.write_text(key.hex() + "\n")
    svc = ServiceProc(tmp, "--signing-key-file", str(keyfile), *args, **kw).up()
    svc.addr = next(iter(svc.client.conn.clients))  # the vehicle's address, as the client saw it
    return svc


def run_cli(*args: str, timeout: float = 300.0, cwd: Path | None = ROOT) -> subprocess.CompletedProcess:
    """``python -m tiltrotor_sitl.cli ARGS``, as a user runs it."""
    return subprocess.run([*CLI, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


def run_mission(script: str, *args: str, timeout: float = 180.0) -> subprocess.CompletedProcess:
    """One of the MAVLink-only scripts in ``mission/`` (a user's client, not the package)."""
    return subprocess.run([sys.executable, str(ROOT / "mission" / script), *args], capture_output=True, text=True,
                          timeout=timeout)
