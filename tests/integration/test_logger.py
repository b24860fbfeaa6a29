"""``tiltrotor-sitl log`` as a subprocess against a real Zenoh sink (fed by a real Simulation):
Parquet and CSV, --samples, SIGINT/SIGTERM flushes, the sidecar, gaps by sequence number,
nothing to connect to; and the .tlog path on a tlog the service wrote."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from tiltrotor_sitl.telemetry import zenoh_sink as zp
from tiltrotor_sitl.telemetry import zenoh_config as zc
from tiltrotor_sitl.service.sinks import VehicleStatus
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.cli.log import SequenceTracker, Verdict
from support.logger_harness import wait_meta
from support.net import free_port
from support.service import SITL, STARTUP_TIMEOUT_S

STATUS = VehicleStatus(system_id=1, mode="OFFBOARD", armed=True, landed_state="IN_AIR", gait="gait1")


@pytest.fixture()
def sink():
    port = free_port()
    s = zp.ZenohTelemetrySink(zc.build_config(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]), 1, state_hz=1000)
    s.port = port
    yield s
    s.close()


def start_logger(port: int, out: Path, *extra: str) -> subprocess.Popen:
    proc = subprocess.Popen([SITL, "log", "--zenoh-connect", f"tcp/127.0.0.1:{port}", "--out", str(out), "--wait", "120",
                             *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # wait until its subscription reaches the sink (the publisher's matching status); bounded
    # generously: the logger's start (imports, a cold numba cache) takes seconds on a loaded machine
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while not subscribed():
        if proc.poll() is not None:
            raise AssertionError(proc.communicate())
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"the logger did not subscribe within {STARTUP_TIMEOUT_S} s: {proc.communicate()}")
        time.sleep(0.05)
    return proc


def subscribed() -> bool:
    return bool(_current_sink and _current_sink._pub_state.matching_status.matching)


_current_sink = None


def publish(sink, sim: Simulation, n_steps: int) -> None:
    """n_steps of 1 ms, published at 2 kHz (a service at --speedup 2 with --zenoh-state-hz 1000).

    Far faster bursts can make the publisher drop samples on a busy machine (Zenoh's DROP
    congestion control, which keeps the vehicle loop from blocking); the logger then reports
    them as gaps, see test_logger_reports_gaps_from_the_stream."""
    t0 = time.perf_counter()
    for i in range(n_steps):
        sink.publish(sim.advance(1), STATUS)
        while time.perf_counter() < t0 + i * 5e-4:
            time.sleep(0.0001)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_parquet_log_is_complete_after_a_signal(sink, tmp_path, sig):
    global _current_sink
    _current_sink = sink
    out = tmp_path / "t.parquet"
    proc = start_logger(sink.port, out, "--flush-s", "0.2")
    sim = Simulation()
    publish(sink, sim, 1500)
    # every sample accounted for by the logger before the signal (its sidecar, rewritten at each
    # flush), not a fixed sleep: a loaded machine delivers late
    wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 1500, proc=proc)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 0, stderr
    assert f"1500 samples written to {out}; 0 missing by sequence in 0 gap(s); stopped by {sig.name}" in stdout
    pf = pq.ParquetFile(out)
    table = pf.read().to_pydict()
    assert table["seq"] == list(range(1500)) and table["t_us"][-1] == 1_500_000
    assert table["mode"][0] == "OFFBOARD" and table["x_m"][-1] == sim.snapshot().position_enu_m[0]
    meta = json.loads(out.with_name("t.parquet.meta.json").read_text())
    assert meta["status"] == f"stopped by {sig.name}" and meta["samples_written"] == 1500
    assert json.loads(pf.metadata.metadata[b"tiltrotor.log_summary"])["samples_received"] == 1500


def test_csv_log_stops_after_n_samples_and_flushes_while_running(sink, tmp_path):
    global _current_sink
    _current_sink = sink
    out = tmp_path / "t.csv"
    proc = start_logger(sink.port, out, "--samples", "800", "--flush-s", "0.1")
    sim = Simulation()
    publish(sink, sim, 300)
    # written to disk while still recording: a hard kill now would lose at most what is in memory
    meta = wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 300, proc=proc)
    with open(out, newline="") as f:
        rows_on_disk = list(csv.DictReader(f))
    assert len(rows_on_disk) == 300 and meta["status"] == "recording" and meta["rows_in_memory_now"] == 0
    publish(sink, sim, 700)
    stdout, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 800 and [int(r["seq"]) for r in rows] == list(range(len(rows)))
    assert float(rows[-1]["t_s"]) == pytest.approx(len(rows) * 1e-3)
    assert "samples written" in stdout


def test_gaps_are_counted_by_sequence_number():
    tr = SequenceTracker()
    for seq in [5, 6, 7, 10, 11, 11, 15]:
        tr.add(seq)
    d = tr.as_dict()
    assert d["first_seq"] == 5 and d["missing"] == 2 + 3 and d["gaps"] == [
        {"after_seq": 7, "missing": 2}, {"after_seq": 11, "missing": 3}]
    assert d["duplicates"] == 1 and d["received"] == 6
    # late samples fill their gap; one from before the first widens the range
    assert tr.add(9) is Verdict.NEW and tr.add(3) is Verdict.NEW
    d = tr.as_dict()
    assert d["missing"] == 1 + 3 + 1 and d["late"] == 2 and d["first_seq"] == 3
    # a restart of the publisher (its liveliness token came back): seq from 0 again, no conflict
    tr.new_epoch()
    assert [tr.add(s, 7) for s in (0, 1)] == [Verdict.NEW, Verdict.NEW]
    assert tr.add(1, 8) is Verdict.CONFLICT and tr.add(1, 7) is Verdict.DUPLICATE
    d = tr.as_dict()
    assert d["restarts"] == 1 and d["missing"] == 5 and d["seq_conflicts"] == 1 and d["received"] == 10
    # the token went away but the stream goes on (a forged token's undeclare, say): no new epoch
    tr.epoch_pending = True
    assert tr.add(2, 7) is Verdict.NEW and tr.as_dict()["restarts"] == 1
    tr.epoch_pending = True
    assert tr.add(0, 9) is Verdict.NEW and tr.as_dict()["restarts"] == 2  # it went back: restarted


def test_logger_reports_gaps_from_the_stream(sink, tmp_path):
    global _current_sink
    _current_sink = sink
    out = tmp_path / "g.parquet"
    proc = start_logger(sink.port, out)
    sim = Simulation()
    publish(sink, sim, 100)
    sink._seq["state"] += 7  # seven samples that never went out (as if lost on the way)
    publish(sink, sim, 100)
    wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 207, proc=proc)
    proc.send_signal(signal.SIGTERM)
    stdout, _ = proc.communicate(timeout=20)
    assert "200 samples written" in stdout and "7 missing by sequence in 1 gap(s)" in stdout
    meta = json.loads(out.with_name("g.parquet.meta.json").read_text())
    assert meta["state"]["1"]["gaps"] == [{"after_seq": 99, "missing": 7}]


def test_nothing_to_listen_to_fails_clearly(tmp_path):
    r = subprocess.run([SITL, "log", "--zenoh-connect", f"tcp/127.0.0.1:{free_port()}", "--out",
                        str(tmp_path / "x.parquet")], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "cannot open the logger session" in r.stderr and "Traceback" not in r.stderr


def test_bad_arguments(tmp_path):
    r = subprocess.run([SITL, "log", "--tlog", str(tmp_path / "none.tlog")], capture_output=True, text=True)
    assert r.returncode == 2 and "no such file" in r.stderr
    r = subprocess.run([SITL, "log", "--samples", "0"], capture_output=True, text=True)
    assert r.returncode == 2 and "must be > 0" in r.stderr


def test_tlog_from_the_service_converts_to_the_same_columns(tmp_path):
    subprocess.run([SITL, "run", "--speedup", "max", "--duration", "5", "--no-default-links", "--mavlink",
                    f"api@udpout:127.0.0.1:{free_port()}", "--no-zenoh", "--out", str(tmp_path / "run")],
                   check=True, capture_output=True, timeout=120)
    out = tmp_path / "tlog.parquet"
    r = subprocess.run([SITL, "log", "--tlog", str(tmp_path / "run" / "flight.tlog"), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    t = pq.read_table(out).to_pydict()
    # LOCAL_POSITION_NED at 30 Hz on the API link over 5 s of simulation time
    assert 140 <= len(t["t_s"]) <= 160
    assert np.all(np.diff(t["t_us"]) > 0) and t["mode"][-1] == "AUTO.LOITER"
    assert all(abs(z) < 1e-6 for z in t["z_m"])  # landed at home


def test_a_log_that_reaches_max_mb_stops_by_itself_and_stays_whole(sink, tmp_path):
    """No --samples, no --duration: only the size cap can end this recording."""
    global _current_sink
    _current_sink = sink
    out = tmp_path / "cap.csv"
    proc = start_logger(sink.port, out, "--max-mb", "0.1", "--flush-s", "0.05")
    sim = Simulation()
    publish(sink, sim, 3000)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert "stopped at --max-mb 0.1 MB (" in stdout and "Traceback" not in stderr
    with open(out, newline="") as f:
        seqs = [int(r["seq"]) for r in csv.DictReader(f)]
    assert seqs == list(range(len(seqs)))  # whole: every row parses, none lost before the cap
    meta = json.loads(out.with_name("cap.csv.meta.json").read_text())
    on_disk = out.stat().st_size + sum(p.stat().st_size for p in tmp_path.glob("cap.csv.*"))
    assert on_disk >= 0.1 * (1 << 20) and meta["samples_written"] == len(seqs)
    assert meta["status"].startswith("stopped at --max-mb 0.1 MB")
