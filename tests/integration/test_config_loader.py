"""One config loader (core/config.py) for simulate, figures and run: a file means the same to
every command, and a refused file gives the same one line (exit 2) from each."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tiltrotor_sitl.cli.config_file import SECTIONS, load_cli_config
from tiltrotor_sitl.core.config import Section, load
from tiltrotor_sitl.errors import CliError, ConfigError, ConfigFileError
from tiltrotor_sitl.flight.params import FlightParams

ROOT = Path(__file__).resolve().parents[2]
EXE = [sys.executable, "-m", "tiltrotor_sitl.cli"]


def _refusal(cmd: str, path: Path, tmp: Path) -> str:
    extra = {"simulate": ["--duration", "0.1", "--out", str(tmp / "s")], "figures": ["--out", str(tmp / "f")],
             "run": ["--no-zenoh", "--no-default-links", "--duration", "0.1", "--out", str(tmp / "r")]}[cmd]
    r = subprocess.run([*EXE, cmd, "--config", str(path), *extra], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert "Traceback" not in r.stderr, r.stderr[-1500:]
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, lines[:5])
    prefix = f"tiltrotor-sitl {cmd}: error: "
    assert lines[0].startswith(prefix), lines[0]
    return lines[0][len(prefix):]


BAD_FILES = [
    ("not UTF-8", b"[vehicle]\nmass_kg = 1.5 # \xff\n", "--config {path}: not UTF-8 text (line 2: byte 26 is 0xff)"),
    ("a refused value", b"# c\n[vehicle]\nmass_kg = -1\n", "config: vehicle.mass_kg: must be > 0, got -1.0 (line 3) in {path}"),
    ("an unknown [flight] key", b"[flight]\ntakeoff_alt_m = 3\nbogus = 1\n", "config: flight.bogus: unknown key"),
]


@pytest.mark.parametrize("what, data, expected", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_every_command_refuses_a_file_with_the_same_line(tmp_path, what, data, expected):
    path = tmp_path / "c.toml"
    path.write_bytes(data)
    answers = {cmd: _refusal(cmd, path, tmp_path) for cmd in ("simulate", "figures", "run")}
    assert len(set(answers.values())) == 1, answers
    assert answers["run"].startswith(expected.format(path=path)), answers["run"]
    assert not (tmp_path / "s").exists() and not (tmp_path / "f").exists()  # refused before writing


def test_the_flight_table_is_a_registered_section(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[flight]\ntakeoff_alt_m = 3.5\n[vehicle]\nmass_kg = 0.5\n")
    loaded = load_cli_config(path, None)
    assert loaded.sim.vehicle.mass_kg == 0.5
    assert loaded.sections["flight"] == FlightParams(takeoff_alt_m=3.5)
    # absent table: the section's defaults; no file: the preset's config and the defaults
    path.write_text("[vehicle]\nmass_kg = 0.5\n")
    assert load_cli_config(path, None).sections["flight"] == FlightParams()
    assert load_cli_config(None, "paper").sections == {"flight": FlightParams()}
    assert [s.name for s in SECTIONS] == ["flight"]
    with pytest.raises(CliError, match=r"flight\.takeoff_alt_m: must be > 0.*\(line 2\)"):
        path.write_text("[flight]\ntakeoff_alt_m = -1\n")
        load_cli_config(path, None)


@dataclass(frozen=True)
class _Extra:
    gain: float = 1.0

    def __post_init__(self):
        if not self.gain > 0:
            raise ConfigError("extra.gain", f"must be > 0, got {self.gain!r}")


def test_a_layer_registers_its_own_table(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[extra]\ngain = 2.0\n")
    assert load(path, sections=(Section("extra", _Extra),)).sections["extra"] == _Extra(2.0)
    with pytest.raises(ConfigError, match=r"extra: unknown section"):
        load(path)  # not registered: refused like any unknown table
    path.write_text("\n[extra]\ngain = 0\n")
    with pytest.raises(ConfigError, match=r"extra\.gain: must be > 0, got 0 \(line 3\) in .*c\.toml"):
        load(path, sections=(Section("extra", _Extra),))


def test_a_long_reason_is_cut_but_the_place_is_kept(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[flight]\ntakeoff_alt_m = "' + "x" * 2000 + '"\n')  # the reason quotes the value
    with pytest.raises(ConfigError) as exc:
        load(path, sections=SECTIONS)
    assert exc.value.key == "flight.takeoff_alt_m" and len(str(exc.value)) < 400
    assert str(exc.value).endswith(f"\u2026 (line 2) in {path}")


def test_file_problems_are_config_file_errors(tmp_path):
    with pytest.raises(ConfigFileError, match=r"--config .*missing\.toml: "):
        load(tmp_path / "missing.toml")
    (tmp_path / "dup.toml").write_text("[vehicle]\nmass_kg = 1.0\nmass_kg = 2.0\n")
    with pytest.raises(ConfigFileError, match="not valid TOML.*line 3"):
        load(tmp_path / "dup.toml")
