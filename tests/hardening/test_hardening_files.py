"""Issue 5, malformed files: a config, a QGC .plan, a Zenoh config.  Each is refused with one
line that names the problem and where it is (line, column, key or item), and no traceback."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from support.service import ROOT, run_cli

REPORT: list[str] = []


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "malformed files:", *REPORT]))


def _one_line(r) -> str:
    lines = [l for l in (r.stdout + r.stderr).strip().splitlines() if l.strip()]
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    assert len(lines) == 1, lines
    return lines[0]


CONFIGS = [
    ("TOML syntax", "[vehicle\nmass_kg = 1.5\n", r"line 1, column \d+"),
    ("a value out of range", "# tilt-rotor\n\n[vehicle]\nmass_kg = -1\n", r"vehicle\.mass_kg.*line 4"),
    ("NaN", "[vehicle]\nmass_kg = nan\n", r"vehicle\.mass_kg.*finite.*line 2"),
    ("a string for a number", "[limits]\n\n\ntilt_max_rad = \"wide\"\n", r"limits\.tilt_max_rad.*number.*line 4"),
    ("an unknown table key", "[flight]\ntakeoff_alt_m = 3\nbogus = 1\n", r"flight\.bogus.*unknown key.*line 3"),
    ("an unknown gait", "gait = \"gait9\"\n", r"gait9"),
    ("not UTF-8", b"[vehicle]\nmass_kg = 1.5 # \xff\n", r"not UTF-8 text \(line 2: byte 26 is 0xff\)"),
]


@pytest.mark.parametrize("what, text, where", CONFIGS, ids=[c[0] for c in CONFIGS])
def test_malformed_config_files(tmp_path, what, text, where):
    f = tmp_path / "bad.toml"
    f.write_bytes(text if isinstance(text, bytes) else text.encode())
    r = run_cli("run", "--no-zenoh", "--no-default-links", "--mavlink", "udpin:127.0.0.1:0", "--config", str(f),
                "--out", str(tmp_path / "run"), "--duration", "0.1")
    line = _one_line(r)
    assert r.returncode == 2, (r.returncode, line)
    assert re.search(where, line), line
    REPORT.append(f"  config, {what}: exit 2: {line.split('error: ', 1)[-1][:110]}")


PLANS = [
    ("JSON syntax", '{"fileType": "Plan", "mission": {"items": [\n {"command": 16,\n "params": [0]}\n',
     r"line \d+ column \d+"),
    ("an item with 6 params", '{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "command": 16, '
                              '"frame": 3, "params": [0, 0, 0, 0, 47.39, 8.54]}]}}', r"item 0.*6 params"),
    ("no mission", '{"fileType": "Plan"}', r"mission"),
]


@pytest.mark.parametrize("what, text, where", PLANS, ids=[p[0] for p in PLANS])
def test_malformed_plan_files(tmp_path, what, text, where):
    f = tmp_path / "bad.plan"
    f.write_text(text)
    r = subprocess.run([sys.executable, str(ROOT / "mission" / "waypoints.py"), "--plan", str(f),
                        "--connect-timeout", "1"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    lines = [l for l in (r.stdout + r.stderr).splitlines() if l.strip()]
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    assert r.returncode == 2  # a malformed input file is a usage error
    bad = [l for l in lines if str(f) in l]
    assert bad and re.search(where, bad[-1]), lines
    REPORT.append(f"  .plan, {what}: exit {r.returncode}: {bad[-1].split(': ', 1)[-1][:110]}")


ZENOH = [
    ("JSON5 syntax", '{\n  mode: "peer",\n  listen: { endpoints: [ "tcp/127.0.0.1:7999" ] \n', r":\d+:\d+"),
    ("a bad mode", '{\n  mode: "captain",\n}\n', r"captain|mode"),
]


@pytest.mark.parametrize("what, text, where", ZENOH, ids=[z[0] for z in ZENOH])
def test_malformed_zenoh_config_files(tmp_path, what, text, where):
    f = tmp_path / "bad.json5"
    f.write_text(text)
    r = run_cli("run", "--no-default-links", "--mavlink", "udpin:127.0.0.1:0", "--zenoh-config", str(f),
                "--out", str(tmp_path / "run"), "--duration", "0.1")
    line = _one_line(r)
    assert r.returncode == 2 and str(f) in line and re.search(where, line), (r.returncode, line)
    REPORT.append(f"  Zenoh config, {what}: exit 2: {line.split('error: ', 1)[-1][:110]}")
