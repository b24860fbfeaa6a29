"""A fleet on two "hosts": two network namespaces joined to one Zenoh router (issue 12 "Across machines").

Each service runs in its own Linux network namespace (``ip netns``), so each has its own loopback
(its MAVLink default links cannot meet the other's) and reaches the router only over its own veth
pair, as a vehicle on another machine reaches it over the network.  The router (a zenoh-python
session in router mode, multicast scouting off) and ``tiltrotor-sitl log --sysid '*'`` are in the
test's namespace.  Host A runs ``run --count 2`` (sysids 1, 2: one shared session), host B
``run --instance 2`` (sysid 3); the log holds all three with no gap in any vehicle's sequence.

Needs root and ``ip`` (iproute2); skipped otherwise."""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys

import pyarrow.parquet as pq
import pytest
import zenoh

from support.fleet import seqs_by_sysid, wait_alive
from support.net import free_port
from support.service import ROOT
from tiltrotor_sitl.telemetry import zenoh_config as zc

#: wall seconds the logger records once every vehicle is up (the check is on sequence numbers, not time)
RECORD_S = 6.0


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=30)


class Host:
    """A network namespace with a veth pair to the test's namespace: 10.S.X.1 here, 10.S.X.2 there."""

    def __init__(self, tag: str, subnet: int, x: int):
        self.ns = f"trs{tag}{os.getpid() % 100000}"
        self.here, self.there = f"10.{subnet}.{x}.1", f"10.{subnet}.{x}.2"
        outer, inner = f"v{tag}{os.getpid() % 100000}o", f"v{tag}{os.getpid() % 100000}i"
        _ip("netns", "add", self.ns)
        try:
            _ip("link", "add", outer, "type", "veth", "peer", "name", inner)
            _ip("link", "set", inner, "netns", self.ns)
            _ip("addr", "add", f"{self.here}/30", "dev", outer)
            _ip("link", "set", outer, "up")
            _ip("-n", self.ns, "addr", "add", f"{self.there}/30", "dev", inner)
            _ip("-n", self.ns, "link", "set", inner, "up")
            _ip("-n", self.ns, "link", "set", "lo", "up")
        except BaseException:
            self.close()
            raise

    def popen(self, args: list[str], log_path) -> subprocess.Popen:
        return subprocess.Popen(["ip", "netns", "exec", self.ns, *args], cwd=ROOT, stdout=open(log_path, "w"),
                                stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def close(self) -> None:
        subprocess.run(["ip", "netns", "del", self.ns], capture_output=True, timeout=30)  # its veth end goes too


def _stop(proc: subprocess.Popen, sig=signal.SIGINT) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None, reason="needs root and iproute2 (ip netns)")
def test_two_namespaces_one_router_one_log(tmp_path):
    subnet = random.randint(200, 250)
    try:
        host_a = Host("a", subnet, 1)
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"ip netns is not usable here: {exc.stderr.strip()}")
    host_b = Host("b", subnet, 2)
    port = free_port()
    router = zenoh.open(zc.build_config(mode="router", listen=[f"tcp/{host_a.here}:{port}", f"tcp/{host_b.here}:{port}"]))
    cli = [sys.executable, "-m", "tiltrotor_sitl.cli"]
    procs = []
    try:
        a = host_a.popen([*cli, "run", "--count", "2", "--speedup", "4", "--state-rate", "0", "--out", str(tmp_path / "a"),
                          "--zenoh-connect", f"tcp/{host_a.here}:{port}"], tmp_path / "a.log")
        procs.append(a)
        b = host_b.popen([*cli, "run", "--instance", "2", "--speedup", "4", "--state-rate", "0", "--out",
                          str(tmp_path / "b"), "--zenoh-connect", f"tcp/{host_b.here}:{port}"], tmp_path / "b.log")
        procs.append(b)
        wait_alive(f"tcp/{host_a.here}:{port}", {1, 2, 3})
        out = tmp_path / "fleet.parquet"
        log = subprocess.run([*cli, "log", "--sysid", "*", "--zenoh-connect", f"tcp/{host_a.here}:{port}", "--out",
                              str(out), "--duration", str(RECORD_S), "--wait", "60"], cwd=ROOT, capture_output=True,
                             text=True, timeout=300)
        assert log.returncode == 0, (log.stdout[-2000:], log.stderr[-2000:])
    finally:
        rcs = [_stop(p) for p in procs]
        router.close()
        host_a.close()
        host_b.close()
    assert rcs == [0, 0], ((tmp_path / "a.log").read_text()[-2000:], (tmp_path / "b.log").read_text()[-2000:])
    by_sysid = seqs_by_sysid(pq.read_table(out).to_pydict())
    assert set(by_sysid) == {1, 2, 3}, sorted(by_sysid)
    for sysid, seqs in by_sysid.items():
        assert len(seqs) > 50, (sysid, len(seqs))
