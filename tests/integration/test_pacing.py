"""Pacing against the wall clock (tiltrotor_sitl/service/pacing.py): a service that falls more than
MAX_LAG_S behind (here: stopped with SIGSTOP, as a laptop lid or a debugger stops it) re-bases
instead of flying a burst of simulated time, and its stop line says how often it did.  The drift
of a service that keeps up is the benchmark's (tests/benchmarks/test_bench_service.py -k drift)."""

from __future__ import annotations

import os
import re
import signal
import time

from support.service import STARTUP_TIMEOUT_S, ServiceProc
from tiltrotor_sitl.service.pacing import MAX_LAG_S

#: how long the service is stopped (wall s): well beyond MAX_LAG_S
STOPPED_S = MAX_LAG_S + 1.5


def test_a_stopped_service_rebases_and_says_so(tmp_path):
    with ServiceProc(tmp_path, speedup=1).up() as svc:
        c = svc.client
        c.wait_type("ATTITUDE", STARTUP_TIMEOUT_S)
        os.kill(svc.proc.pid, signal.SIGSTOP)
        try:
            time.sleep(STOPPED_S)
        finally:
            os.kill(svc.proc.pid, signal.SIGCONT)
        resumed_ms = c.t_ms
        # the vehicle clock goes on from where it stopped (waited on in vehicle time)
        c.wait(lambda m: c.t_ms >= resumed_ms + 500, STARTUP_TIMEOUT_S, "0.5 s of vehicle time after SIGCONT")
        assert svc.stop() == 0
    log = svc.log()
    rebased = re.search(r"behind the wall clock (\d+) times? and re-based", log)
    assert rebased and int(rebased.group(1)) >= 1, log[-2000:]
    # it did not sprint to catch up: the stopped time is missing from the vehicle's clock
    m = re.search(r"([\d.]+) s simulated in ([\d.]+) s", log)
    assert m and float(m.group(1)) < float(m.group(2)) - (STOPPED_S - MAX_LAG_S), log[-2000:]
