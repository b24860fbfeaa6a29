"""``log --out X.mcap`` (issue 13, files): a real logger subprocess on a real Zenoh sink
(loopback, scouting off) writes the live view's channels with Foxglove schemas; the file
reads back with the ``mcap`` library (indexed, chunked, a summary), its counts agree with the
sidecar, its seq has no gaps, and the scene decoded from the file's own protobuf schemas
agrees with the state rows (tilts, position).  After a SIGKILL the file, without its summary,
still reads up to the last chunk, and ``analyze`` reads it."""

from __future__ import annotations

import collections
import json
import math
import subprocess
import sys

import pytest
from mcap.reader import NonSeekingReader, make_reader

from support.foxglove_decode import Decoder
from support.logger_harness import kill_logger_after, ROOT, start_logger, stop_logger, wait_meta
from tiltrotor_sitl.analysis.logs import MCAP_STATE_SCHEMA_PREFIX, read_log
from tiltrotor_sitl.telemetry.log_schema import LOG_COLUMN_NAMES, LOG_SCHEMA
from tiltrotor_sitl.telemetry.scene import tilt_from_orientation

EXPECTED = {"/tf": ("foxglove.FrameTransform", "protobuf"), "/scene": ("foxglove.SceneUpdate", "protobuf"),
            "/vehicle/1/state": (LOG_SCHEMA, "json"), "/status": ("foxglove.Log", "protobuf")}


def _messages(path, *, streaming: bool):
    """[(topic, schema name, encoding, log_time, decoded)] and the error that ended a stream."""
    dec, out, err = Decoder(), [], None
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True) if streaming else make_reader(f)
        try:
            for schema, channel, msg in reader.iter_messages(log_time_order=False):
                dec.register(schema.name, channel.message_encoding, schema.data)
                out.append((channel.topic, schema.name, channel.message_encoding, msg.log_time,
                            dec.decode(schema.name, channel.message_encoding, msg.data)))
        except Exception as exc:
            err = exc
    return out, err


def _check_scene_against_state(msgs) -> int:
    """Every scene and transform against the state row of the same log time."""
    state = {t: m for topic, _, _, t, m in msgs if topic == "/vehicle/1/state"}
    checked = 0
    for topic, _, _, t, m in msgs:
        # a column a MAVLink source has not filled yet is null: drawn as 0 (a quaternion as identity)
        row = {k: (v if v is not None else 1.0 if k == "qw" else 0.0) for k, v in state[t].items()}
        if topic == "/scene":
            air = next(e for e in m.entities if e.id == "vehicle1/airframe")
            assert air.frame_id == "vehicle1" and len(air.cylinders) == 4 and len(air.arrows) == 4
            for i, c in enumerate(air.cylinders):
                q = c.pose.orientation
                alpha = tilt_from_orientation(i, {"x": q.x, "y": q.y, "z": q.z, "w": q.w})
                assert math.isclose(alpha, row[f"tilt{i + 1}_rad"], rel_tol=1e-9, abs_tol=1e-12)
            checked += 1
        elif topic == "/tf":
            assert (m.parent_frame_id, m.child_frame_id) == ("world", "vehicle1")
            assert (m.translation.x, m.translation.y, m.translation.z) == (row["x_m"], row["y_m"], row["z_m"])
            assert (m.rotation.w, m.rotation.x) == (row["qw"], row["qx"])
    return checked


def test_mcap_log_has_the_views_channels_counts_and_no_gaps(vehicle, tmp_path):
    out = tmp_path / "flight.mcap"
    proc = start_logger(vehicle, out, "--flush-s", "0.2")
    vehicle.publish(600)
    wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 600, proc=proc)
    rc, stdout, stderr = stop_logger(proc)
    assert rc == 0, stderr
    meta = json.loads(out.with_name(out.name + ".meta.json").read_text())
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None and summary.chunk_indexes
    assert {c.topic for c in summary.channels.values()} >= {"/tf", "/scene", "/vehicle/1/state"}
    for ch in summary.channels.values():
        assert (summary.schemas[ch.schema_id].name, ch.message_encoding) == EXPECTED[ch.topic]
    msgs, err = _messages(out, streaming=False)
    assert err is None
    counts = collections.Counter(topic for topic, *_ in msgs)
    n = meta["samples_written"]
    assert n > 0 and counts["/tf"] == counts["/scene"] == counts["/vehicle/1/state"] == n
    assert summary.statistics.message_count == sum(counts.values())
    seqs = [m["seq"] for topic, *_, m in msgs if topic == "/vehicle/1/state"]
    assert sorted(seqs) == list(range(seqs[0], seqs[0] + len(seqs))) and meta["missing_by_sequence"] == 0
    row = next(m for topic, *_, m in msgs if topic == "/vehicle/1/state")
    assert set(row) == set(LOG_COLUMN_NAMES)
    assert any(abs(m[f"tilt{i}_rad"]) > 1e-3 for topic, *_, m in msgs if topic == "/vehicle/1/state"
               for i in range(1, 5)), "the tilts never moved: the tilt check would be empty"
    assert _check_scene_against_state(msgs) == n
    cols = read_log(out)
    assert len(cols["t_us"]) == n and list(cols["seq"]) == seqs


def test_sigkilled_mcap_reads_up_to_the_last_chunk_and_analyze_reads_it(vehicle, tmp_path):
    out = tmp_path / "k.mcap"
    m = kill_logger_after(vehicle, out)
    msgs, err = _messages(out, streaming=True)
    assert err is not None, "a killed writer left a whole file: the test killed nothing"
    states = [x for topic, *_, x in msgs if topic == "/vehicle/1/state"]
    assert len(states) >= m["samples_written"]  # every row flushed before the sidecar said so
    _check_scene_against_state(msgs)
    notes: list[str] = []
    assert len(read_log(out, notes)["t_us"]) == len(states) and "last complete chunk" in notes[0]
    r = subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", "analyze", str(out), "--window", "all"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "k-analysis" / "summary.json").read_text())
    assert s["rows_in_log"] == len(states)


def test_the_analysis_layer_reads_the_loggers_schema():
    assert LOG_SCHEMA.startswith(MCAP_STATE_SCHEMA_PREFIX)


def test_mcap_resume_is_refused(tmp_path):
    out = tmp_path / "x.mcap"
    out.write_bytes(b"")
    r = subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", "log", "--out", str(out), "--resume"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "cannot be appended" in r.stderr


def test_a_tlog_converts_to_mcap(tmp_path):
    from support.net import free_port
    subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--speedup", "max", "--duration", "5",
                    "--no-default-links", "--mavlink", f"api@udpout:127.0.0.1:{free_port()}", "--no-zenoh",
                    "--out", str(tmp_path / "run")], cwd=ROOT, check=True, capture_output=True, timeout=300)
    out = tmp_path / "flight.mcap"
    r = subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", "log", "--tlog", str(tmp_path / "run" / "flight.tlog"),
                        "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    msgs, err = _messages(out, streaming=False)
    assert err is None
    counts = collections.Counter(topic for topic, *_ in msgs)
    meta = json.loads(out.with_name(out.name + ".meta.json").read_text())
    assert counts["/tf"] == counts["/scene"] == counts["/vehicle/1/state"] == meta["samples_written"] > 100
    _check_scene_against_state(msgs)
    # the tilt-rotor's own columns come from SERVO_OUTPUT_RAW and DET_RATIO (sample and hold):
    # each logged value lies within what the vehicle's own table held over the last 0.2 s,
    # give or take one PWM step (TR_W_MAX / 1000 for a rotor, 1.25 pi / 500 for a tilt)
    import numpy as np
    import pyarrow.csv as pacsv
    truth = pacsv.read_csv(tmp_path / "run" / "state.csv").to_pydict()
    t_true = np.asarray(truth["t_s"])
    rows = [m for topic, *_, m in msgs if topic == "/vehicle/1/state"]
    filled = [r for r in rows if r["tilt1_rad"] is not None and r["det_ratio"] is not None]
    assert len(filled) >= len(rows) - 10
    steps = {"rotor": 600.0 / 1000 + 1e-6, "tilt": 1.25 * math.pi / 500 + 1e-6, "det_ratio": 1e-6}
    moved = 0
    for r in filled:
        window = (t_true >= r["t_s"] - 0.2 - 1e-9) & (t_true <= r["t_s"] + 1e-9)
        for name in [f"rotor{i}_rad_s" for i in range(1, 5)] + [f"tilt{i}_rad" for i in range(1, 5)] + ["det_ratio"]:
            ref = np.asarray(truth[name])[window]
            tol = steps["rotor" if name.startswith("rotor") else "tilt" if name.startswith("tilt") else "det_ratio"]
            assert ref.min() - tol <= r[name] <= ref.max() + tol, (name, r["t_s"], r[name], ref)
            moved += bool(abs(r[name]) > 0.1 and name.startswith("tilt"))
    assert moved, "no tilt away from zero: the comparison would be empty"


def test_simulate_mcap_analyzes_like_its_parquet(tmp_path):
    out = tmp_path / "sim"
    r = subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", "simulate", "--duration", "20", "--mcap",
                        "--progress", "never", "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    msgs, err = _messages(out / "state.mcap", streaming=False)
    assert err is None and _check_scene_against_state(msgs) > 0
    got = {}
    for name in ("state.mcap", "state.parquet"):
        r = subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", "analyze", str(out / name), "--window", "all",
                            "--lap-s", "5", "--out", str(tmp_path / name)], cwd=ROOT, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr
        got[name] = json.loads((tmp_path / name / "summary.json").read_text())
    a, b = got["state.mcap"], got["state.parquet"]
    assert a["rows_in_log"] == b["rows_in_log"] > 0
    for key, v in b["tracking"].items():
        if isinstance(v, float):
            assert math.isclose(a["tracking"][key], v, rel_tol=1e-9, abs_tol=1e-12), key
