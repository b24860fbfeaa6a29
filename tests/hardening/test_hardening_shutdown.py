"""Issue 5, shutdown and logging faults.

* SIGINT, SIGTERM, SIGHUP (the terminal closed) and SIGQUIT of a flying service: the .tlog
  and the state table are complete up to the signal (no gap, nothing torn at the end) and
  parse (README "Hardening report", class 12); each of them also at random moments from start-up on.
* A disk that fills mid-run (a small tmpfs: ENOSPC; a file size limit: EFBIG): each file is
  cut back to its last whole record, so the state table parses and the tlog parses to its
  last whole frame (README "Hardening report", class 7).
* SIGKILL of the logger mid-run: its file is readable up to its last flush, and its sidecar
  says how much it may have missed.
* A full disk (the run folder's files on /dev/full, which fails every write with ENOSPC) or an
  unwritable run folder: the service says so clearly and keeps flying.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time

import pyarrow.csv as pacsv
import pytest
from pymavlink import mavutil

from support.service import ROOT, ServiceProc, run_cli
from support.net import free_port
from support.pilot import arm_and_takeoff

M = mavutil.mavlink
REPORT: list[str] = []
STATE_DT_S = 0.02  # the state table's default 50 Hz


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "shutdown and logging faults:", *REPORT]))


def _tlog_frames(path):
    """(timestamp_s, msg) of every frame; asserts the file is whole frames to its last byte."""
    mlog = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (m := mlog.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            out.append((m._timestamp, m))
    size = os.path.getsize(path)
    assert sum(8 + len(m.get_msgbuf()) for _, m in out) == size, "torn or foreign bytes in the tlog"
    return out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT],
                         ids=["SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT"])
def test_signals_leave_a_complete_tlog_and_state_table(tmp_path, sig):
    svc = ServiceProc(tmp_path, speedup=20)
    c = svc.client
    try:
        svc.up()
        arm_and_takeoff(c, 3.0)
        c.wait_sim(c.t_ms + 5000)
        seen_ms = c.t_ms
        svc.proc.send_signal(sig)
        rc = svc.proc.wait(20)
    finally:
        svc.close()
    assert rc == 0, svc.log()[-2000:]
    log = svc.log()
    assert "Traceback" not in log
    stop = re.search(r"stopped at t = ([\d.]+) s .*?; (\d+) frames", log)
    t_stop, n_frames = float(stop[1]), int(stop[2])
    frames = _tlog_frames(svc.out / "flight.tlog")
    assert len(frames) == n_frames  # every frame the service counted is on disk
    t0 = frames[0][0]
    last = frames[-1][0] - t0
    assert t_stop - 0.1 <= last <= t_stop + 1e-6, (last, t_stop)  # up to the signal (streams at >= 10 Hz)
    assert last * 1000 >= seen_ms - 50  # at least what the client saw
    hb = [t for t, m in frames if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
    assert max(b - a for a, b in zip(hb, hb[1:])) <= 1.0 + 1e-6  # no gap in the 1 Hz heartbeat
    # the state table: every 20 ms from 0 to the stop, parseable to its last row
    table = pacsv.read_csv(svc.out / "state.csv")
    t = table.column("t_s").to_pylist()
    assert t[0] == 0.0 and t_stop - STATE_DT_S - 1e-9 <= t[-1] <= t_stop + 1e-9, (t[-1], t_stop)
    steps = {round(b - a, 6) for a, b in zip(t, t[1:])}
    assert steps == {STATE_DT_S}, steps
    assert not any(math.isnan(v) for v in table.column("z_m").to_pylist())
    REPORT.append(f"  {sig.name}: tlog {n_frames} frames to t = {last:.3f} s (stop {t_stop:.3f} s), parse; "
                  f"state table {len(t)} rows every 20 ms to {t[-1]:.2f} s; nothing lost")


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_sigkill_of_the_logger_leaves_a_readable_file_that_says_what_it_missed(tmp_path, fmt):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    svc = subprocess.Popen([sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--no-default-links", "--mavlink",
                            "udpin:127.0.0.1:0", "--speedup", "5", "--zenoh-listen", endpoint, "--out",
                            str(tmp_path / "run")], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    out = tmp_path / f"flight.{fmt}"
    logger = subprocess.Popen([sys.executable, "-m", "tiltrotor_sitl.cli", "log", "--zenoh-connect", endpoint,
                               "--out", str(out), "--format", fmt, "--flush-s", "0.5", "--quiet"], cwd=ROOT,
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        meta_path = out.with_name(out.name + ".meta.json")
        end = time.time() + 30
        while time.time() < end:  # recording for a while, with a few flushes behind it
            if meta_path.exists():
                try:
                    meta = json.loads(meta_path.read_text())
                except json.JSONDecodeError:
                    meta = {}
                if meta.get("samples_written", 0) >= 500:
                    break
            time.sleep(0.2)
        else:
            raise AssertionError(f"the logger wrote nothing: {logger.stdout.read() if logger.poll() else ''}")
        time.sleep(0.3)  # between two flushes
        logger.send_signal(signal.SIGKILL)
        logger.wait(10)
    finally:
        for p in (logger, svc):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                p.wait(20)
    meta = json.loads(meta_path.read_text())  # written atomically: always whole
    assert meta["status"] == "recording"  # it never got to say "closed": a reader knows it was cut
    on_disk = meta["samples_written"]
    at_risk = meta["max_rows_in_memory"]
    assert at_risk > 0 and meta["flush_interval_s"] == 0.5
    if fmt == "csv":
        rows = pacsv.read_csv(out).num_rows
    else:
        import pyarrow.parquet as pq
        try:
            rows = pq.read_table(out).num_rows
        except Exception as exc:  # a Parquet file without its footer
            pytest.fail(f"the Parquet log is unreadable after SIGKILL: {exc}")
    assert rows >= on_disk, (rows, meta)
    REPORT.append(f"  SIGKILL of the logger ({fmt}): {rows} rows readable, sidecar: {on_disk} written at the last "
                  f"flush, at most {at_risk} rows in memory (what a kill may lose), status 'recording'")


# ------------------------------------------------------------------ disk full, unwritable folder
@pytest.mark.parametrize("victim", ["flight.tlog", "state.csv"])
def test_a_full_disk_is_reported_and_the_vehicle_keeps_flying(tmp_path, victim):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this system")
    run = tmp_path / "run"
    run.mkdir()
    (run / victim).symlink_to("/dev/full")  # every write: ENOSPC, as on a full disk
    svc = ServiceProc(tmp_path, "--overwrite", speedup=20)  # the folder holds the /dev/full link
    c = svc.client
    try:
        svc.up()
        c.wait(lambda m: m.get_type() == "STATUSTEXT" and any("Logging stopped" in t for _, _, t in c.texts), 15,
               "the logging error")
        text = next(t for _, sev, t in c.texts if "Logging stopped" in t and sev <= 3)  # ERROR or worse
        assert victim in text and "No space left on device" in text, text
        arm_and_takeoff(c, 3.0)  # and it flies on
        c.wait_sim(c.t_ms + 3000)
        assert c.armed() and abs(c.last["LOCAL_POSITION_NED"].z + 3.0) < 0.05
        assert svc.stop() == 0
    finally:
        svc.close()
    log = svc.log()
    assert "Traceback" not in log
    warn = [l for l in log.splitlines() if "run folder is incomplete" in l]
    assert len(warn) == 1 and victim in warn[0] and "not written" in warn[0], log[-1500:]
    other = "state.csv" if victim == "flight.tlog" else "flight.tlog"
    if other == "flight.tlog":
        assert _tlog_frames(run / other)  # the other file is whole
    else:
        assert pacsv.read_csv(run / other).num_rows > 0
    REPORT.append(f"  full disk ({victim}): STATUSTEXT ERROR '{text.split(': ', 1)[0]}: ...', flew on (took off to 3 m), "
                  f"stop line names the loss; the other file complete")


def test_an_unwritable_run_folder_is_refused_at_start(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    r = run_cli("run", "--no-zenoh", "--no-default-links", "--mavlink", "udpin:127.0.0.1:0", "--out",
                str(blocker / "run"), "--duration", "1", timeout=60)
    lines = (r.stdout + r.stderr).strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and str(blocker) in lines[0], (r.returncode, lines)
    assert "Traceback" not in r.stderr
    REPORT.append(f"  unwritable run folder at start: exit 2, one line: {lines[0][:90]}")


# ------------------------------------------------------------------ README "Hardening report" class 12: signals at random moments, a disk that fills
def _state_whole(path) -> int:
    """Rows of a state table whose every line is complete (the header's column count, a newline)."""
    data = path.read_bytes()
    assert data.endswith(b"\n"), f"torn last line: {data[-80:]!r}"
    lines = data.split(b"\n")[:-1]
    n_cols = lines[0].count(b",")
    assert all(l.count(b",") == n_cols for l in lines), "a torn line"
    rows = pacsv.read_csv(path).num_rows
    assert rows == len(lines) - 1
    return rows


def _wait_log(svc, text: str, timeout: float = 60.0) -> None:
    end = time.time() + timeout
    while time.time() < end:  # bounded
        if text in svc.log():
            return
        time.sleep(0.02)
    raise AssertionError(f"no {text!r} in the log: {svc.log()[-1000:]}")


SIGNAL_SEED = 11
SIGNALS = [signal.SIGHUP, signal.SIGQUIT, signal.SIGTERM, signal.SIGINT]


@pytest.mark.parametrize("case", range(12))
def test_stop_signals_at_random_moments_leave_whole_files_and_the_stop_line(tmp_path, case):
    """From the first start-up line on (the stop handlers are installed before it, ahead of
    the kernel warm-up), a stop signal at any moment: before the loop starts, before the
    first heartbeat, in flight."""
    import random

    rng = random.Random(SIGNAL_SEED * 100 + case)
    sig = SIGNALS[case % len(SIGNALS)]
    delay_s = rng.uniform(0.0, 3.0)
    svc = ServiceProc(tmp_path, speedup=rng.choice([1, 5, 20]))
    try:
        _wait_log(svc, "tiltrotor-sitl: vehicle sysid")
        time.sleep(delay_s)
        svc.proc.send_signal(sig)
        rc = svc.proc.wait(30)
    finally:
        svc.close()
    log = svc.log()
    assert rc == 0, (sig.name, delay_s, log[-1500:])
    assert "Traceback" not in log
    stop = re.search(r"stopped at t = ([\d.]+) s .*?; (\d+) frames", log)
    assert stop, log[-1500:]
    frames = _tlog_frames(svc.out / "flight.tlog")
    assert len(frames) == int(stop[2])
    rows = _state_whole(svc.out / "state.csv")
    REPORT.append(f"  {sig.name} {delay_s:.2f} s after the first line: exit 0, stop at t = {float(stop[1]):.3f} s, "
                  f"tlog {len(frames)} whole frames, state table {rows} whole rows")


def _tmpfs(path, size: str):
    """A tmpfs of ``size`` at ``path`` (root only), or None."""
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    return path if r.returncode == 0 else None


@pytest.mark.parametrize("how", ["tmpfs-ENOSPC", "fsize-EFBIG"])
def test_a_disk_that_fills_mid_run_leaves_whole_records(tmp_path, how):
    import resource

    limit = 300_000
    preexec = None
    mnt = None
    if how == "tmpfs-ENOSPC":
        mnt = _tmpfs(tmp_path / "disk", "256k")
        if mnt is None:
            pytest.skip("cannot mount a tmpfs here (not root)")
        base = mnt
    else:
        base = tmp_path

        def preexec():  # every file the service writes stops growing at `limit` bytes (SIGXFSZ is ignored)
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    try:
        client = None
        cmd_out = base / "run"
        from support.mavlink_client import Client
        client = Client()
        cmd = [sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--no-zenoh", "--no-default-links", "--speedup", "20",
               "--mavlink", f"api@udpout:127.0.0.1:{client.port}", "--out", str(cmd_out)]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                preexec_fn=preexec, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            client.wait_type("HEARTBEAT", 60)
            client.wait(lambda m: sum("Logging stopped" in t for _, _, t in client.texts) >= 2, 120,
                        "both files stopped")
            arm_and_takeoff(client, 3.0)  # it flies on
            client.wait_sim(client.t_ms + 2000)
            assert client.armed()
            proc.send_signal(signal.SIGTERM)
            out, _ = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate(timeout=10)
            client.close()
        assert proc.returncode == 0 and "Traceback" not in out, out[-1500:]
        texts = [t for _, _, t in client.texts if "Logging stopped" in t]
        reason = "No space left on device" if how == "tmpfs-ENOSPC" else "File too large"
        assert all(reason in t for t in texts), texts
        warn = [l for l in out.splitlines() if "run folder is incomplete" in l]
        assert len(warn) == 2, out[-1500:]
        frames = _tlog_frames(cmd_out / "flight.tlog")  # whole frames to the last byte
        rows = _state_whole(cmd_out / "state.csv")  # whole lines to the last byte
        sizes = {p.name: p.stat().st_size for p in cmd_out.iterdir()}
    finally:
        if mnt is not None:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)  # lazy: the parsers may hold files
    REPORT.append(f"  disk full mid-run ({how}): both files stopped at a whole record ({sizes}); tlog {len(frames)} "
                  f"frames parse to the end, state table {rows} rows parse; flew on; the stop line names the loss")


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGTERM], ids=["SIGHUP", "SIGTERM"])
def test_the_terminal_gone_then_a_stop_signal(tmp_path, sig):
    """A closed terminal: stdout and stderr lead nowhere (every write EPIPE), then SIGHUP.  The
    console counts the lost lines; the service still closes its files and exits 0."""
    from support.mavlink_client import Client

    client = Client()
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--no-zenoh", "--no-default-links",
                             "--speedup", "10", "--mavlink", f"api@udpout:127.0.0.1:{client.port}", "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        client.wait_type("HEARTBEAT", 60)
        proc.stdout.close()  # the reader is gone
        client.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, 9)  # something to print into the void
        client.wait_sim(client.t_ms + 3000)
        proc.send_signal(sig)
        rc = proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        client.close()
    assert rc == 0, rc
    frames = _tlog_frames(out / "flight.tlog")
    rows = _state_whole(out / "state.csv")
    REPORT.append(f"  the terminal gone, then {sig.name}: exit 0, tlog {len(frames)} whole frames, state table {rows} "
                  f"whole rows")
