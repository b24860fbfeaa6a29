"""Issue 11, classes 4, 7 and 10 for the logger: where it may write, what a full disk leaves,
and ``analyze`` reading what a kill or a full disk leaves.

* ``log --out``: a table of hostile paths (an existing folder, an input, the same input via
  a link or ``..``, no or an unknown suffix, an existing log without ``--resume``, a foreign
  file with it): each refused with one line and exit 2, and nothing on disk changed.
  ``--resume`` appends to a CSV (cutting a torn line) and to a Parquet part directory or file.
* A full disk, for real: a small tmpfs (root) and RLIMIT_FSIZE (EFBIG, anyone), filling at
  the start, mid-run and at the compaction: the logger reports it, exits 1 with its stop
  line, and what is on disk is whole.
* ``analyze`` reads a Parquet part directory, a run folder of ``run --out`` whose state.csv
  ends in a torn line, and a CSV with a short row.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from support.logger_harness import kill_logger_after, meta_of, ROOT, start_logger, stop_line, stop_logger, wait_meta
from support.net import free_port
from tiltrotor_sitl.telemetry.log_schema import CSV_HEADER

REPORT: list[str] = []


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "logger files, full disks, analyze:", *REPORT]))


def cli(*args, cwd=None, timeout=60, **kw):
    return subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", *args], cwd=cwd or ROOT, capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, "PYTHONPATH": str(ROOT)}, **kw)


def tree(path) -> dict[str, str]:
    """Every file under path with a hash of its bytes (links as their target)."""
    out = {}
    for p in sorted(path.rglob("*")):
        rel = str(p.relative_to(path))
        if p.is_symlink():
            out[rel] = "-> " + os.readlink(p)
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[rel] = "dir"
    return out


# ------------------------------------------------------------------ class 4: where --out may point
def _setup(tmp, case):
    (tmp / "runs").mkdir()
    (tmp / "runs" / "precious.txt").write_text("a week of flights")
    (tmp / "in.csv").write_text("not a tlog, but an input\n")
    (tmp / "x.csv.meta.json").write_text('{ mode: "client" }\n')  # a Zenoh config, oddly named
    (tmp / "old.csv").write_text(CSV_HEADER + "\r\n")
    (tmp / "other.csv").write_text("a,b,c\r\n1,2,3\r\n")
    pq.write_table(pa.table({"a": [1, 2]}), tmp / "foreign.parquet")
    (tmp / "dir.parquet").mkdir()
    (tmp / "dir.parquet" / "notes.md").write_text("mine")
    os.link(tmp / "in.csv", tmp / "hard.csv")
    (tmp / "sym.csv").symlink_to(tmp / "in.csv")
    (tmp / "null.csv").symlink_to("/dev/null")
    (tmp / "lone.csv.events.jsonl").write_text("{}\n")


PATHS = [
    # (what, arguments, the refusal says)
    ("an existing folder (was: deleted recursively)", ["--out", "runs"], "suffix names the format"),
    ("an existing folder named .parquet", ["--out", "dir.parquet"], "exists"),
    ("the same, with --resume", ["--out", "dir.parquet", "--resume"], "other files than a log"),
    ("--out equal to --tlog (was: input destroyed)", ["--tlog", "in.csv", "--out", "in.csv"], "overwrite the input --tlog"),
    ("--out a hard link of --tlog", ["--tlog", "in.csv", "--out", "hard.csv", "--resume"], "overwrite the input"),
    ("--out a symlink to --tlog", ["--tlog", "in.csv", "--out", "sym.csv", "--resume"], "overwrite the input"),
    ("--out the --tlog via ..", ["--tlog", "in.csv", "--out", "runs/../in.csv"], "overwrite the input"),
    ("a sidecar would overwrite --zenoh-config", ["--zenoh-config", "x.csv.meta.json", "--out", "x.csv"],
     "x.csv.meta.json would overwrite the input --zenoh-config"),
    ("no suffix (was: silently Parquet)", ["--out", "flight"], "it has none"),
    ("an unknown suffix", ["--out", "flight.txt"], "not '.txt'"),
    ("a backup suffix", ["--out", "flight.parquet.bak"], "not '.bak'"),
    ("MCAP against --format", ["--out", "flight.mcap", "--format", "csv"], "ambiguous"),
    ("--format against the suffix", ["--out", "flight.parquet", "--format", "csv"], "ambiguous"),
    ("an existing log without --resume", ["--out", "old.csv"], "--resume appends to it"),
    ("a CSV of another header, --resume", ["--out", "other.csv", "--resume"], "header differs"),
    ("a foreign Parquet file, --resume", ["--out", "foreign.parquet", "--resume"], "not a tiltrotor log"),
    ("a device, --resume", ["--out", "null.csv", "--resume"], "not a regular file"),
    ("sidecars without their log", ["--out", "lone.csv"], "exists without its log"),
]


@pytest.mark.parametrize("what, args, says", PATHS, ids=[p[0] for p in PATHS])
def test_out_paths_that_are_refused(tmp_path, what, args, says):
    _setup(tmp_path, what)
    before = tree(tmp_path)
    # a Zenoh endpoint nobody listens on: the refusal must come before any connection
    extra = [] if "--tlog" in args or "--zenoh-config" in args else ["--zenoh-connect", f"tcp/127.0.0.1:{free_port()}"]
    r = cli("log", *extra, *args, cwd=tmp_path)
    lines = (r.stdout + r.stderr).strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, (r.returncode, lines)
    assert says in lines[0], lines[0]
    assert tree(tmp_path) == before  # nothing created, nothing changed, nothing deleted
    REPORT.append(f"  --out {what}: exit 2, one line, disk unchanged: {lines[0].split('error: ', 1)[-1][:90]}")


def test_resume_appends_to_csv_and_parquet_logs(vehicle, tmp_path):
    results = []
    for name in ("r.csv", "r.parquet", "k.parquet"):
        out = tmp_path / name
        proc = start_logger(vehicle, out, "--flush-s", "0.05")
        vehicle.publish(200)
        wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 200, proc=proc)
        if name == "k.parquet":  # killed: a part directory is what is left
            proc.kill()
            proc.wait(30)
            assert out.is_dir()
        else:
            assert stop_logger(proc)[0] == 0
        first = meta_of(out)["samples_written"]
        if name == "r.csv":
            with open(out, "ab") as f:
                f.write(b"1.5,2,3")  # a torn record, as a kill mid-write would leave
        r = cli("log", "--zenoh-connect", vehicle.endpoint, "--out", str(out))
        assert r.returncode == 2 and "--resume" in r.stderr  # never silently appended to
        proc = start_logger(vehicle, out, "--flush-s", "0.05", "--resume")
        vehicle.publish(150)
        wait_meta(out, lambda m: m["samples_written"] + m["state"].get("1", {}).get("missing", 0) >= 150, proc=proc)
        rc, stdout, _ = stop_logger(proc)
        m = meta_of(out)
        t = pacsv.read_csv(out) if name.endswith(".csv") else pq.read_table(out)
        assert rc == 0 and m["resumed"]["rows_before"] == first and out.exists()
        assert t.num_rows == first + m["samples_written"], (t.num_rows, first, m)
        assert t.column_names[0] == "t_us" and sorted(t.column("seq").to_pylist()) == t.column("seq").to_pylist()
        if name == "r.csv":
            assert m["resumed"]["torn_bytes_cut"] == 7 and out.read_bytes().count(CSV_HEADER.encode()) == 1
        else:
            assert out.is_file()  # compacted again
        results.append(f"{name} {first}+{m['samples_written']} rows")
    REPORT.append(f"  --resume: {', '.join(results)} (CSV torn line of 7 bytes cut; killed part directory continued)")


# ------------------------------------------------------------------ class 7: a full disk
def _tmpfs(path, size_kb: int) -> bool:
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)], capture_output=True)
    return r.returncode == 0


def _umount(path) -> None:
    subprocess.run(["umount", "-l", str(path)], capture_output=True)


def _fsize_limit(limit: int):
    def pre():  # EFBIG instead of SIGXFSZ beyond the limit, as a quota or a small disk would give
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


# RLIMIT_FSIZE limits one file: only the CSV (one growing file) can meet it; Parquet parts are small
@pytest.mark.parametrize("disk, fmt", [("tmpfs", "csv"), ("tmpfs", "parquet"), ("RLIMIT_FSIZE", "csv")])
def test_a_full_disk_mid_run_keeps_a_whole_log_and_the_stop_line(vehicle, tmp_path, fmt, disk):
    where = tmp_path / "disk"
    limit = 96 * 1024
    if disk == "tmpfs":
        if os.geteuid() != 0 or not _tmpfs(where, 160):
            pytest.skip("cannot mount a tmpfs here (not root)")
    else:
        where.mkdir()
    out = where / f"full.{fmt}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    try:
        proc = subprocess.Popen([sys.executable, "-m", "tiltrotor_sitl.cli", "log", "--zenoh-connect", vehicle.endpoint,
                                 "--out", str(out), "--flush-s", "0.05", "--wait", "300"], cwd=ROOT, env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                preexec_fn=_fsize_limit(limit) if disk == "RLIMIT_FSIZE" else None)
        while not vehicle.sink._pub_state.matching_status.matching and proc.poll() is None:
            vehicle.publish(1)  # also waits
        for _ in range(200):  # bounded: 200 x 100 samples, far more than the disk holds
            if proc.poll() is not None:
                break
            vehicle.publish(100)
        stdout, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 1 and "Traceback" not in stderr, (proc.returncode, stderr[-2000:])
        line = stop_line(stdout)
        assert "write failed" in line and ("No space left on device" in line or "File too large" in line), line
        m = meta_of(out)  # the last sidecar written whole, or the final one
        assert m["schema"] == "tiltrotor.log/1"
        if fmt == "csv":
            data = out.read_bytes()
            assert data.endswith(b"\r\n")  # cut back to the last complete record
            rows = pacsv.read_csv(out).num_rows
        else:
            assert not list(out.glob(".*.tmp")) if out.is_dir() else True  # no half part left
            rows = pq.read_table(out).num_rows
            a = cli("analyze", str(out), "--window", "all", "--out", str(tmp_path / "an"))
            assert a.returncode == 0, a.stderr  # what a full disk leaves, analyze reads (class 10)
        on_disk = int(line.split(" rows on disk")[0].rsplit(" ", 1)[-1])
        assert rows == on_disk > 0, (rows, line)
        REPORT.append(f"  full disk ({disk}, {fmt}): exit 1, stop line '...{line.split('; ')[-1][:80]}', "
                      f"{rows} rows whole on disk" + (", part directory kept and analyzed" if fmt == "parquet" else
                                                        ", file ends with a complete record"))
    finally:
        if proc.poll() is None:
            proc.kill()
        if disk == "tmpfs":
            _umount(where)


def test_a_disk_full_from_the_start_is_one_line(tmp_path):
    where = tmp_path / "disk"
    if os.geteuid() != 0 or not _tmpfs(where, 16):
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        with open(where / "filler", "wb") as f:
            try:
                f.write(b"\0" * (64 * 1024))
            except OSError:
                pass
        r = cli("log", "--zenoh-connect", f"tcp/127.0.0.1:{free_port()}", "--out", str(where / "x.csv"))
        lines = (r.stdout + r.stderr).strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "No space left on device" in lines[0], lines
        REPORT.append(f"  full disk at the start: exit 2, one line: {lines[0].split('error: ', 1)[-1][:80]}")
    finally:
        _umount(where)


def test_no_room_to_compact_keeps_the_part_directory(vehicle, tmp_path):
    """The parts fit, the compacted copy does not: the directory stays (readable), exit 0."""
    where = tmp_path / "disk"
    out = where / "c.parquet"
    proc = None
    if os.geteuid() != 0 or not _tmpfs(where, 1024):
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        proc = start_logger(vehicle, out, "--flush-s", "0.05")
        vehicle.publish(400)
        wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 400, proc=proc)
        free = shutil.disk_usage(where).free
        with open(where / "filler", "wb") as f:  # leave less than a compacted copy needs
            f.write(b"\0" * max(0, free - 4096))
        rc, stdout, _ = stop_logger(proc)
        assert out.is_dir() and pq.read_table(out).num_rows == meta_of(out)["samples_written"]
        REPORT.append(f"  no room to compact: exit {rc}, part directory kept, {pq.read_table(out).num_rows} rows readable")
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        _umount(where)


# ------------------------------------------------------------------ class 10: analyze reads folders
@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("svc") / "run"
    subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--speedup", "max", "--duration", "20",
                    "--no-default-links", "--mavlink", f"api@udpout:127.0.0.1:{free_port()}", "--no-zenoh", "--out",
                    str(out)], cwd=ROOT, check=True, capture_output=True, timeout=300)
    return out


def test_analyze_reads_a_run_folder_whose_state_csv_ends_torn(run_folder, tmp_path):
    folder = tmp_path / "run"
    shutil.copytree(run_folder, folder)
    rows = pacsv.read_csv(folder / "state.csv").num_rows
    with open(folder / "state.csv", "ab") as f:
        f.write(b"20.02,0.0,0.0,0.00")  # the line a full disk or a kill cut
    r = cli("analyze", str(folder), "--window", "all")
    assert r.returncode == 0, r.stderr
    assert "skipped a torn last line (18 bytes without a newline)" in r.stdout
    s = json.loads((tmp_path / "run-analysis" / "summary.json").read_text())
    assert s["rows_in_log"] == rows and s["table"].endswith("state.csv")
    REPORT.append(f"  analyze run folder, state.csv torn: exit 0, {rows} rows read, note printed")


def test_analyze_reads_a_killed_loggers_part_directory(vehicle, tmp_path):
    out = tmp_path / "k.parquet"
    m = kill_logger_after(vehicle, out)
    r = cli("analyze", str(out), "--window", "all")
    assert r.returncode == 0 and out.is_dir(), r.stderr
    s = json.loads((tmp_path / "k-analysis" / "summary.json").read_text())
    assert s["rows_in_log"] >= m["samples_written"] and s["log_meta"]["status"] == "recording"
    REPORT.append(f"  analyze a SIGKILLed logger's part directory: exit 0, {s['rows_in_log']} rows")


def test_analyze_skips_short_rows_and_refuses_an_empty_folder(run_folder, tmp_path):
    text = (run_folder / "state.csv").read_text().splitlines(keepends=True)
    text.insert(5, "1.0,2.0\n")
    (tmp_path / "short.csv").write_text("".join(text))
    r = cli("analyze", str(tmp_path / "short.csv"), "--window", "all", "--out", str(tmp_path / "a"))
    assert r.returncode == 0 and "skipped 1 row(s) with the wrong number of fields" in r.stdout, r.stderr
    (tmp_path / "empty").mkdir()
    r = cli("analyze", str(tmp_path / "empty"))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "a folder without a log" in lines[0]
