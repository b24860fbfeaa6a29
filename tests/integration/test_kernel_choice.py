"""Which kernel a process runs (core/backend.py; README "Speed"): the C extension by default,
numba when ``TILTROTOR_KERNEL=numba`` or ``NUMBA_DISABLE_JIT=1`` asks for it, numba with one
warning when the extension is missing or was built from another layout.py, and a clear error
for ``TILTROTOR_KERNEL=c`` without it or for an unknown value.  Each case is a fresh process."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from support.service import ROOT
from tiltrotor_sitl.core import backend

HAVE_C = backend.Backend.C in backend.available()
PROBE = ("import sys; from tiltrotor_sitl.core import backend; from tiltrotor_sitl.core.sim import Simulation; "
         "Simulation(); print(backend.BACKEND.value, 'numba' in sys.modules)")
FALLBACK = "the C kernel is not available"


def _probe(package_root: Path, tmp: Path, **env) -> subprocess.CompletedProcess:
    e = {k: v for k, v in os.environ.items() if k not in ("TILTROTOR_KERNEL", "NUMBA_DISABLE_JIT")}
    e.update(PYTHONPATH=str(package_root), NUMBA_CACHE_DIR=str(tmp / "numba-cache"), **env)
    return subprocess.run([sys.executable, "-c", PROBE], env=e, cwd=tmp, capture_output=True, text=True, timeout=300)


def _copy(dst: Path, with_extension: bool) -> Path:
    ignore = ["__pycache__", "*.nbi", "*.nbc"] + ([] if with_extension else ["*.so"])
    shutil.copytree(ROOT / "tiltrotor_sitl", dst / "tiltrotor_sitl", ignore=shutil.ignore_patterns(*ignore))
    return dst


@pytest.mark.skipif(not HAVE_C, reason="the C extension is not built here")
@pytest.mark.parametrize(("env", "want"), [
    ({}, "c False"),
    ({"TILTROTOR_KERNEL": "c"}, "c False"),
    ({"TILTROTOR_KERNEL": "numba"}, "numba True"),
    ({"TILTROTOR_KERNEL": " NUMBA "}, "numba True"),
    ({"NUMBA_DISABLE_JIT": "1"}, "numba True"),
])
def test_the_environment_picks_the_kernel(tmp_path, env, want):
    r = _probe(ROOT, tmp_path, **env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == want.split()
    assert FALLBACK not in r.stderr


def test_an_unknown_kernel_name_is_refused(tmp_path):
    r = _probe(ROOT, tmp_path, TILTROTOR_KERNEL="fortran")
    assert r.returncode != 0
    assert "TILTROTOR_KERNEL='fortran': expected 'c', 'numba' or unset (auto)" in r.stderr


def test_without_the_extension_numba_runs_and_says_so_once(tmp_path):
    root = _copy(tmp_path / "pkg", with_extension=False)
    r = _probe(root, tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["numba", "True"]
    assert r.stderr.count(FALLBACK) == 1 and "does not load" in r.stderr
    forced = _probe(root, tmp_path, TILTROTOR_KERNEL="c")  # asked for by name: an error, not a fallback
    assert forced.returncode != 0 and "tiltrotor_sitl.core._ckernel does not load" in forced.stderr


@pytest.mark.skipif(not HAVE_C, reason="the C extension is not built here")
def test_an_extension_built_from_another_layout_is_not_used(tmp_path):
    root = _copy(tmp_path / "pkg", with_extension=True)
    layout = root / "tiltrotor_sitl" / "core" / "layout.py"
    text = layout.read_text()
    anchor = '    ("position_enu_m", ("x_m", "y_m", "z_m"), TABLE | SAMPLE),\n'
    assert anchor in text
    layout.write_text(text.replace(anchor, '    ("inserted", ("inserted_a",), TABLE),\n' + anchor))
    r = _probe(root, tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["numba", "True"]
    assert r.stderr.count(FALLBACK) == 1 and "built from another tiltrotor_sitl/core/layout.py" in r.stderr
    # and numba's cache, keyed on kernel.py only, is off until kernel.LAYOUT_SHA256 follows
    assert "numba's cache is off" in r.stderr
