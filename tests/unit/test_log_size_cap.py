"""``log --max-mb``: the recorder stops at the first flush that reaches the cap, never before,
and a resumed log already at the cap is refused (telemetry/log_recorder.py, "Size cap")."""

from __future__ import annotations

import argparse
import csv

import pytest

from tiltrotor_sitl.cli.log import log_main, register
from tiltrotor_sitl.errors import CliError
from tiltrotor_sitl.telemetry.log_recorder import DEFAULT_MAX_MB, Recorder, log_bytes_on_disk
from tiltrotor_sitl.telemetry.log_schema import LOG_COLUMNS_TYPED
from tiltrotor_sitl.telemetry.recorder import DEFAULT_MAX_LOG_MB

_VALUE = {"int64": 0, "int32": 1, "float64": 0.125, "string": "OFFBOARD", "bool": True}


def _row(seq: int) -> dict:
    row = {name: _VALUE[kind] for name, kind in LOG_COLUMNS_TYPED}
    row.update(seq=seq, t_us=seq * 1000, x_m=seq * 1e-3)
    return row


def test_the_default_cap_is_the_run_folders():
    assert DEFAULT_MAX_MB == DEFAULT_MAX_LOG_MB


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_recording_stops_at_the_first_flush_past_the_cap_and_keeps_every_row(tmp_path, fmt):
    out = tmp_path / f"t.{fmt}"
    cap_mb = 0.05
    rec = Recorder(out, fmt, "test", 1.0, max_mb=cap_mb)
    seq, flushes = 0, 0
    while not rec.full:
        before = log_bytes_on_disk(out)
        assert before < cap_mb * (1 << 20), "a flush that started over the cap"
        for _ in range(100):
            rec.add_state(_row(seq))
            seq += 1
        rec.flush()
        flushes += 1
        assert flushes < 10_000
    assert log_bytes_on_disk(out) >= cap_mb * (1 << 20)
    assert rec.full.startswith(f"stopped at --max-mb {cap_mb:g} MB (")
    summary = rec.close(rec.full)
    assert summary["samples_written"] == seq and summary["size_cap_reached"] == rec.full
    if fmt == "csv":
        with open(out, newline="") as f:
            assert [int(r["seq"]) for r in csv.DictReader(f)] == list(range(seq))
    else:
        import pyarrow.parquet as pq
        assert pq.read_table(out).column("seq").to_pylist() == list(range(seq))


def _args(tmp_path, *argv):
    p = argparse.ArgumentParser()
    register(p.add_subparsers())
    return p.parse_args(["log", *argv])


def test_a_resumed_log_already_at_the_cap_is_refused_before_recording(tmp_path):
    out = tmp_path / "t.csv"
    rec = Recorder(out, "csv", "test", 1.0)
    for seq in range(200):
        rec.add_state(_row(seq))
    rec.close("complete")
    size = log_bytes_on_disk(out)
    before = out.read_bytes()
    # no source given: the refusal comes before any source is opened
    args = _args(tmp_path, "--out", str(out), "--resume", "--max-mb", f"{size / 2 / (1 << 20):.6f}")
    with pytest.raises(CliError, match=r"already hold .* at or over --max-mb"):
        log_main(args)
    assert out.read_bytes() == before


@pytest.mark.parametrize("bad", ["0", "-1", "nan", "inf", "x"])
def test_a_bad_cap_is_a_usage_error(tmp_path, bad, capsys):
    with pytest.raises(SystemExit) as e:
        _args(tmp_path, "--max-mb", bad)
    assert e.value.code == 2
    assert "--max-mb" in capsys.readouterr().err
