"""Instructions per service-loop iteration, counted by valgrind's callgrind: a figure that does
not move with the machine's other load (CPU seconds on this shared 2-core machine vary by 20 %
from run to run; the instruction count by about 0.5 %, from start-up's hashing and imports).

The scripted flight of tests/support/loop_flight.py (no client, PX4's default streams on a GCS
and an API link, the tlog and the state table) runs for LONG_S and for SHORT_S of simulation;
the difference of the two totals over the difference of their iterations is the loop's cost,
start-up excluded.  With TILTROTOR_BENCH_BASELINE the baseline tree runs the same script, and
both trees must send the same frames (the script's hash): a speed-up that changes behaviour
fails here.  Kernel time (the sends' syscalls) is not counted: callgrind sees user space only.

    TILTROTOR_BENCH_BASELINE=/tmp/base python -m pytest -s tests/benchmarks/test_bench_loop_instructions.py
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from support.service import ROOT

BASELINE = os.environ.get("TILTROTOR_BENCH_BASELINE")
SHORT_S, LONG_S = 5.0, 15.0
SCRIPT = Path(__file__).resolve().parents[1] / "support" / "loop_flight.py"


def _count(root: Path, seconds: float) -> tuple[int, int, str]:
    """(instructions, loop iterations, frames' hash) of the scripted flight of ``root``'s tree."""
    cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable, str(SCRIPT), str(seconds)]
    p = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=1200,
                       env={**os.environ, "PYTHONPATH": str(root)})
    ir = re.search(r"Collected : (\d+)", p.stderr)
    it = re.search(r"iterations (\d+) hash (\w+)", p.stdout)
    assert ir and it, p.stdout + p.stderr[-2000:]
    return int(ir.group(1)), int(it.group(1)), it.group(2)


def _per_iteration(root: Path) -> tuple[float, str]:
    ir0, n0, _ = _count(root, SHORT_S)
    ir1, n1, digest = _count(root, LONG_S)
    return (ir1 - ir0) / (n1 - n0), digest


@pytest.mark.timeout(3600)
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_instructions_per_loop_iteration():
    mine, digest = _per_iteration(ROOT)
    line = f"\n[bench] service loop: {mine / 1000:.1f} k instructions per iteration (callgrind, {LONG_S:g} s - {SHORT_S:g} s)"
    if BASELINE:
        base, base_digest = _per_iteration(Path(BASELINE))
        line += (f"\n[bench]   baseline {BASELINE}: {base / 1000:.1f} k instructions per iteration; "
                 f"ratio {mine / base:.3f}; frames {'the same' if digest == base_digest else 'DIFFERENT'}")
        assert digest == base_digest, "this tree sends other frames than the baseline (tests/support/loop_flight.py)"
    print(line)
