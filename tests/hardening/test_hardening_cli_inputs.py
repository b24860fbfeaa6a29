"""Issue 11, class 11: every file-taking flag of every command answers a hostile file with one
line on stderr and exit 2, and finishes.

Found: a deeply nested TOML gave a traceback; a FIFO as config or key file hung; /dev/zero was
read until memory ran out; ``run --out`` on an earlier run's folder silently overwrote its tlog.

The table: a FIFO, /dev/zero, /dev/urandom, a folder, a symlink loop, a missing file, a file
over the size cap (sparse: its size is what is refused), invalid UTF-8, NUL bytes, and nesting
at several depths (TOML arrays, inline tables, dotted keys and tables (tomllib is quadratic
in a dotted key's length: a 1 MiB one would take minutes), JSON5 objects up to the depth
that crashed Zenoh's parser with SIGSEGV, JSON arrays in a .plan), for ``run --config``,
``simulate --config``, ``figures --config``, ``run --signing-key-file``, ``run --zenoh-config``,
``log --zenoh-config`` and ``mission/waypoints.py --plan``.  Each case runs in a subprocess
under a timeout (a hang fails the test, it does not stall it).  Permission cases are left out:
the tests run as root, who reads everything.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from support.service import ROOT
from tiltrotor_sitl.core.config import CONFIG_MAX_BYTES, CONFIG_MAX_DEPTH
from tiltrotor_sitl.mavlink.signing_keys import KEY_FILE_MAX_BYTES
from tiltrotor_sitl.telemetry.zenoh_config import ZENOH_CONFIG_MAX_BYTES, ZENOH_CONFIG_MAX_DEPTH

REPORT: list[str] = []
TIMEOUT_S = 90  # generous on a loaded 2-core machine; a hang is caught, never waited out


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", f"hostile files: {len(REPORT)} cases, each exit 2 with one line:", *REPORT]))


def _toml_arrays(d):
    return f"[simulation]\ninitial_position_enu_m = {'[' * d}{']' * d}\n"


def _toml_inline(d):
    return "[vehicle]\nmass_kg = " + "{a = " * d + "1" + "}" * d + "\n"


def _toml_dotted(d):
    return "[" + ".".join(["vehicle"] + ["a"] * d) + "]\nx = 1\n"


def _toml_inline_dotted(d):
    return "[vehicle]\nmass_kg = {" + ".".join(["a"] * d) + " = 1}\n"


def _json5(d):
    return "{ metadata: " + "{a: " * d + "1" + "}" * d + " }\n"


def _plan(d):
    return '{"fileType": "Plan", "mission": {"items": ' + "[" * d + "]" * d + "}}"


GENERIC = ["fifo", "/dev/zero", "/dev/urandom", "folder", "symlink loop", "missing", "over the cap", "not UTF-8",
           "NUL bytes"]
DEPTHS = {
    "toml": [("arrays", _toml_arrays, d) for d in (CONFIG_MAX_DEPTH + 1, 100, 600, 100_000)]
    + [("inline tables", _toml_inline, d) for d in (CONFIG_MAX_DEPTH + 1, 600, 100_000)]
    + [("inline dotted keys", _toml_inline_dotted, d) for d in (CONFIG_MAX_DEPTH + 1, 100_000)]
    + [("dotted tables", _toml_dotted, d) for d in (CONFIG_MAX_DEPTH + 1, 100_000)],
    "json5": [("objects", _json5, d) for d in (ZENOH_CONFIG_MAX_DEPTH + 1, 1000, 100_000)],
    "plan": [("arrays", _plan, d) for d in (1000, 100_000)],
    "key": [],
}
CAPS = {"toml": CONFIG_MAX_BYTES, "json5": ZENOH_CONFIG_MAX_BYTES, "key": KEY_FILE_MAX_BYTES, "plan": 8 << 20}


def _command(flag: str, path: str, tmp) -> list[str]:
    cli = [sys.executable, "-m", "tiltrotor_sitl.cli"]
    run = [*cli, "run", "--no-default-links", "--mavlink", "udpin:127.0.0.1:0", "--out", str(tmp / "run"),
           "--duration", "0.1", "--speedup", "max"]
    return {
        "run --config": [*run, "--no-zenoh", "--config", path],
        "simulate --config": [*cli, "simulate", "--duration", "0.1", "--out", str(tmp / "sim"), "--config", path],
        "figures --config": [*cli, "figures", "--out", str(tmp / "fig"), "--config", path],
        "run --signing-key-file": [*run, "--no-zenoh", "--signing-key-file", path],
        "run --zenoh-config": [*run, "--zenoh-config", path],
        "log --zenoh-config": [*cli, "log", "--zenoh-config", path, "--out", str(tmp / "log.csv"), "--duration",
                               "1"],
        "waypoints.py --plan": [sys.executable, str(ROOT / "mission" / "waypoints.py"), "--plan", path,
                                "--connect-timeout", "1"],
    }[flag]


#: flag -> (the format it reads, the hostile inputs it gets); the three --config flags share one
#: loader (params.read_toml), so two of them get a sample of the table
FLAGS = {
    "run --config": ("toml", GENERIC + ["depth"]),
    "simulate --config": ("toml", ["fifo", "/dev/zero", "over the cap", "depth"]),
    "figures --config": ("toml", ["fifo", "/dev/urandom", "depth"]),
    "run --signing-key-file": ("key", GENERIC),
    "run --zenoh-config": ("json5", GENERIC + ["depth"]),
    "log --zenoh-config": ("json5", ["fifo", "/dev/zero", "depth"]),
    "waypoints.py --plan": ("plan", GENERIC + ["depth"]),
}


def _cases():
    for flag, (fmt, inputs) in FLAGS.items():
        for what in inputs:
            if what == "depth":
                depths = DEPTHS[fmt] if flag in ("run --config", "run --zenoh-config", "waypoints.py --plan") \
                    else DEPTHS[fmt][-1:]
                for kind, make, d in depths:
                    yield pytest.param(flag, fmt, ("depth", kind, make, d), id=f"{flag}-{kind} {d} deep")
            else:
                yield pytest.param(flag, fmt, what, id=f"{flag}-{what}")


def _hostile(tmp, fmt: str, what) -> str:
    """Make the hostile input in ``tmp`` and return its path."""
    if isinstance(what, tuple):
        _, kind, make, d = what
        p = tmp / f"deep.{fmt}"
        p.write_text(make(d))
        return str(p)
    if what.startswith("/dev/"):
        return what
    p = tmp / f"input.{fmt}"
    if what == "fifo":
        os.mkfifo(p)
    elif what == "folder":
        p.mkdir()
    elif what == "symlink loop":
        os.symlink(tmp / "other", p)
        os.symlink(p, tmp / "other")
    elif what == "missing":
        pass
    elif what == "over the cap":
        with open(p, "wb") as f:
            f.truncate(CAPS[fmt] + 1)  # sparse: no disk used
    elif what == "not UTF-8":
        p.write_bytes(b"[vehicle]\nmass_kg = 1.5 # \xff\xfe\n" if fmt == "toml" else b"{ mode: \"peer\" \xff }"
                      if fmt == "json5" else b"\xff" * 64 if fmt == "key" else b'{"fileType": "\xff"}')
    elif what == "NUL bytes":
        p.write_bytes(b"\x00" * 64 + b"\n")
    return str(p)


@pytest.mark.parametrize("flag, fmt, what", list(_cases()))
def test_hostile_file_is_one_line_and_exit_2(tmp_path, flag, fmt, what):
    path = _hostile(tmp_path, fmt, what)
    try:
        r = subprocess.run(_command(flag, path, tmp_path), cwd=ROOT, capture_output=True, text=True,
                           timeout=TIMEOUT_S, env={**os.environ, "TILTROTOR_SIGNING_KEY": ""})
    except subprocess.TimeoutExpired:
        pytest.fail(f"{flag} {what}: still running after {TIMEOUT_S} s (hangs on this input)")
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert "Traceback" not in r.stderr, r.stderr[-1500:]
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, lines[:5], r.stdout[-500:])
    assert path in lines[0] or os.path.basename(path) in lines[0], lines[0]
    assert len(lines[0]) < 600, len(lines[0])
    label = what if isinstance(what, str) else f"{what[1]} {what[3]} deep"
    REPORT.append(f"  {flag}, {label}: {lines[0].split(': ', 2)[-1][:100]}")


def test_run_out_on_an_earlier_run_folder_is_refused_unless_overwrite(tmp_path):
    base = [sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--no-zenoh", "--no-default-links", "--mavlink",
            "udpin:127.0.0.1:0", "--duration", "0.2", "--speedup", "max", "--out", str(tmp_path / "run")]
    first = subprocess.run(base, cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert first.returncode == 0, first.stderr[-1500:]
    tlog = (tmp_path / "run" / "flight.tlog").read_bytes()
    assert tlog
    again = subprocess.run(base, cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S)
    lines = [l for l in again.stderr.splitlines() if l.strip()]
    assert again.returncode == 2 and len(lines) == 1 and "--overwrite" in lines[0], (again.returncode, lines)
    assert (tmp_path / "run" / "flight.tlog").read_bytes() == tlog  # nothing already written is lost
    # a folder that only holds a state table is an earlier run too; a plain file is not a folder
    (tmp_path / "state-only").mkdir()
    (tmp_path / "state-only" / "state.csv").write_text("t_s\n0\n")
    (tmp_path / "a-file").write_text("x")
    for out in ("state-only", "a-file"):
        r = subprocess.run([*base[:-1], str(tmp_path / out)], cwd=ROOT, capture_output=True, text=True,
                           timeout=TIMEOUT_S)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    forced = subprocess.run([*base, "--overwrite"], cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert forced.returncode == 0, forced.stderr[-1500:]
    REPORT.append(f"  run --out on an earlier run: {lines[0].split('error: ', 1)[-1][:100]}; tlog kept byte for "
                  f"byte; --overwrite replaces it")
