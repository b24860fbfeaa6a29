"""A fleet across two service processes joined by one Zenoh router (issue 12 "Across machines").

On loopback: a Zenoh router (a zenoh-python session in router mode, multicast scouting off), a
``run --count 2`` process (sysids 1, 2: one shared session) and a ``run --instance 2`` process
(sysid 3), both ``--zenoh-connect`` to the router as vehicles on other hosts would, and one
``tiltrotor-sitl log --sysid '*'`` fed by the router alone.  ``mission/fleet_circle.py --count 3``
flies all three on PX4's API ports 14540..14542; the log then holds every vehicle under its sysid,
with no gap in any vehicle's sequence numbers."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import zenoh

from support.fleet import Fleet, client_on, seqs_by_sysid, wait_alive
from support.net import free_port
from support.service import ROOT, run_mission
from tiltrotor_sitl.telemetry import zenoh_config as zc


def test_two_services_one_router_one_log_of_the_fleet_circle(tmp_path):
    for port in (14540, 14541, 14542):  # fleet_circle.py listens there: skip if another test holds one
        client_on(port).close()
    router_port = free_port()
    router = zenoh.open(zc.build_config(mode="router", listen=[f"tcp/127.0.0.1:{router_port}"]))
    connect = ["--zenoh-connect", f"tcp/127.0.0.1:{router_port}"]
    a = Fleet(tmp_path, "--count", "2", *connect, "--state-rate", "0", name="host-a")
    b = Fleet(tmp_path, "--instance", "2", *connect, "--state-rate", "0", name="host-b")
    logger = None
    out = tmp_path / "fleet.parquet"
    try:
        wait_alive(f"tcp/127.0.0.1:{router_port}", {1, 2, 3})
        logger = subprocess.Popen([sys.executable, "-m", "tiltrotor_sitl.cli", "log", "--sysid", "*", *connect,
                                   "--out", str(out), "--wait", "300"], cwd=ROOT, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        flown = run_mission("fleet_circle.py", "--count", "3", "--laps", "1", "--connect-timeout", "60",
                            "--max-rms-m", "0.05", timeout=600)
        assert flown.returncode == 0, (flown.stdout[-3000:], flown.stderr[-2000:])
        for k in (1, 2, 3):
            assert f"vehicle {k} (phase" in flown.stdout
    finally:
        rc_a, rc_b = a.stop(), b.stop()
        if logger is not None:
            time.sleep(1.0)  # the last samples through the router
            logger.send_signal(signal.SIGTERM)
            log_out, log_err = logger.communicate(timeout=60)
        router.close()
    assert rc_a == 0 and rc_b == 0, (a.log()[-2000:], b.log()[-2000:])
    assert logger.returncode == 0, (log_out[-2000:], log_err[-2000:])
    table = pq.read_table(out).to_pydict()
    by_sysid = seqs_by_sysid(table)
    assert set(by_sysid) == {1, 2, 3}, sorted(by_sysid)
    for sysid, seqs in by_sysid.items():
        assert len(seqs) > 1000, (sysid, len(seqs))  # the whole flight at 50 Hz of vehicle time
    # each vehicle flew: its altitude in the log reached the circle's 3 m
    for sysid in (1, 2, 3):
        z = [p for s, p in zip(table["sysid"], table["z_m"]) if s == sysid]
        assert max(z) > 2.8, (sysid, max(z))
