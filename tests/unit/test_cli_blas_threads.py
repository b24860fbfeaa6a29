"""The command line runs numpy's BLAS on one thread unless the user chose a number (cli/main.py):
the package's matrices are 3x3 to 8x8, where BLAS threads only spin."""

from __future__ import annotations

import os
import subprocess
import sys

PROBE = ("import tiltrotor_sitl.cli.main, os, numpy; "
         "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'], os.environ['MKL_NUM_THREADS'])")


def _probe(**env: str) -> str:
    base = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    return subprocess.run([sys.executable, "-c", PROBE], env={**base, **env}, capture_output=True, text=True,
                          check=True).stdout.split()


def test_one_blas_thread_by_default():
    assert _probe() == ["1", "1", "1"]


def test_a_users_choice_is_kept():
    assert _probe(OPENBLAS_NUM_THREADS="4", OMP_NUM_THREADS="2") == ["4", "2", "1"]
