"""Issue 11, class 12 for the logger: SIGINT, SIGTERM, SIGHUP (the terminal closed) and SIGQUIT
(Ctrl-\\) each stop a real ``tiltrotor-sitl log`` cleanly, before any sample, in the middle of
a stream with flushes going on, and after it: the stop line, the sidecar, a compacted Parquet
file or a whole CSV, rows = received.  The service side is test_hardening_shutdown.py."""

from __future__ import annotations

import json
import signal
import threading

import pyarrow.parquet as pq
import pytest

from support.logger_harness import meta_of, read_table, start_logger, stop_line, stop_logger, wait_meta

REPORT: list[str] = []


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "logger vs signals:", *REPORT]))


# ------------------------------------------------------------------ signals (class 12)
SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT]


@pytest.mark.parametrize("moment", ["before any sample", "while publishing", "after the stream"])
@pytest.mark.parametrize("sig", SIGNALS, ids=[s.name for s in SIGNALS])
def test_every_terminal_signal_stops_the_logger_cleanly(vehicle, tmp_path, sig, moment):
    fmt = "parquet" if sig in (signal.SIGINT, signal.SIGHUP) else "csv"
    out = tmp_path / f"s.{fmt}"
    proc = start_logger(vehicle, out, "--flush-s", "0.05")
    sig_again = sig
    if moment == "while publishing":
        vehicle.publish(300)
        wait_meta(out, lambda m: m["samples_written"] > 0, proc=proc)
        t = threading.Thread(target=vehicle.publish, args=(2000,))
        t.start()
        try:
            wait_meta(out, lambda m: m["samples_written"] >= 400 or not t.is_alive(), proc=proc)
        finally:
            proc.send_signal(sig)  # mid-stream, flushes every 50 ms going on
        t.join()
        sig_again = None
    elif moment == "after the stream":
        vehicle.publish(300)
        wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 300, proc=proc)
    rc, stdout, stderr = stop_logger(proc, sig_again)
    assert "Traceback" not in stderr, stderr
    line = stop_line(stdout)
    assert line.endswith(f"stopped by {sig.name}"), line
    m = meta_of(out)
    assert m["status"] == f"stopped by {sig.name}" and m["rows_in_memory_now"] == 0
    if fmt == "parquet":
        assert out.is_file()  # compacted: one file, with the run's summary in its metadata
        pf = pq.ParquetFile(out)
        assert json.loads(pf.metadata.metadata[b"tiltrotor.log_summary"])["status"] == f"stopped by {sig.name}"
    rows = len(read_table(out)["seq"])
    assert rows == m["samples_written"] == m["samples_received"]
    assert rc == (1 if rows == 0 else 0)  # nothing received is exit 1, as before
    REPORT.append(f"  {sig.name} {moment}: stop line, sidecar '{m['status']}', {fmt} {'compacted' if fmt == 'parquet' else 'whole'}, "
                  f"{rows} rows = received")


def test_sighup_with_the_terminal_gone_still_closes_the_log(vehicle, tmp_path):
    """Closing the terminal: SIGHUP, and stdout is gone too (the stop line cannot be printed)."""
    out = tmp_path / "hup.parquet"
    proc = start_logger(vehicle, out, "--flush-s", "0.05")
    vehicle.publish(300)
    wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 300, proc=proc)
    proc.stdout.close()  # nobody reads any more
    proc.send_signal(signal.SIGHUP)
    proc.wait(60)
    stderr = proc.stderr.read()
    m = meta_of(out)
    assert proc.returncode == 0 and "Traceback" not in stderr, stderr
    assert m["status"] == "stopped by SIGHUP" and out.is_file() and pq.read_table(out).num_rows == m["samples_written"]
    REPORT.append(f"  SIGHUP with stdout closed: rc 0, {m['samples_written']} rows compacted, sidecar says SIGHUP")
