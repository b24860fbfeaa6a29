"""``tiltrotor-sitl sweep`` on real Dask: a ``dask scheduler`` and two ``dask worker`` processes on
127.0.0.1 started here (always killed), against the embedded local cluster; a worker killed
mid-sweep; a sweep interrupted by SIGINT and resumed.  Short cases keep it cheap."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.dataset as ds
import pytest

from support.net import free_port
from support.service import CLI, ROOT, run_cli

#: bounded waits (the machine may be loaded): a cluster comes up, a sweep finishes
UP_TIMEOUT_S = 180.0
SWEEP_TIMEOUT_S = 400.0

SPEC_50 = """\
[sweep]
seed = 5

[base.run]
duration_s = 0.3
reference = "circle"

[grid]
gait = ["gait1", "gait2"]
"simulation.initial_roll_rad" = {linspace = [-0.4, 0.4, 5]}
"simulation.initial_pitch_rad" = [-0.4, -0.2, 0.0, 0.2, 0.4]
"""


def _spec(tmp_path: Path, text: str, name: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def _start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def _rows(folder: Path) -> list[dict]:
    return ds.dataset(folder / "results", format="parquet").to_table().to_pylist()


def _parts(folder: Path) -> int:
    return len(list((folder / "results").glob("*.parquet"))) if (folder / "results").exists() else 0


def _wait_for(cond, what: str, timeout_s: float = SWEEP_TIMEOUT_S, poll_s: float = 0.05) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(poll_s)


class Cluster:
    def __init__(self):
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.scheduler = _start("distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                "--no-dashboard")
        self.workers = [self.add_worker() for _ in range(2)]

    def add_worker(self) -> subprocess.Popen:
        return _start("distributed.cli.dask_worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                      "--no-nanny", "--no-dashboard")

    def wait_for_workers(self, n: int) -> None:
        from distributed import Client
        with Client(self.address, timeout=f"{UP_TIMEOUT_S:.0f}s") as client:
            client.wait_for_workers(n, timeout=UP_TIMEOUT_S)

    def stop(self) -> None:
        for p in [*self.workers, self.scheduler]:
            _stop(p)


@pytest.fixture(scope="module")
def cluster():
    c = Cluster()
    try:
        c.wait_for_workers(2)
        yield c
    finally:
        c.stop()


def test_remote_cluster_rows_equal_the_local_clusters(cluster, tmp_path):
    spec = _spec(tmp_path, SPEC_50, "fifty.toml")
    remote, local = tmp_path / "remote", tmp_path / "local"
    r = run_cli("sweep", str(spec), "--out", str(remote), "--scheduler", cluster.address, "--progress", "never",
                timeout=SWEEP_TIMEOUT_S)
    assert r.returncode == 0, r.stderr
    assert "50 cases" in r.stdout and "on 2 workers" in r.stdout
    r = run_cli("sweep", str(spec), "--out", str(local), "--workers", "2", "--progress", "never",
                timeout=SWEEP_TIMEOUT_S)
    assert r.returncode == 0, r.stderr
    a = {row["case_id"]: row for row in _rows(remote)}
    b = {row["case_id"]: row for row in _rows(local)}
    assert len(a) == len(_rows(remote)) == 50 and a.keys() == b.keys()
    for cid in a:
        ra, rb = dict(a[cid]), dict(b[cid])
        ra.pop("wall_s"), rb.pop("wall_s")
        assert ra == rb, cid
    reasons = {row["exit_reason"] for row in a.values()}
    assert "COMPLETED" in reasons  # the cases really flew (gait2's tilted starts may be lost: an outcome)
    assert {row["gait"] for row in a.values()} == {"gait1", "gait2"}
    # one table in every reader that is installed
    for name in ("pandas", "polars", "duckdb"):
        try:
            mod = __import__(name)
        except ImportError:
            continue
        if name == "pandas":
            assert len(mod.read_parquet(remote / "results")) == 50
        elif name == "polars":
            assert mod.read_parquet(str(remote / "results" / "*.parquet")).height == 50
        else:
            assert mod.sql(f"select count(*) from '{remote}/results/*.parquet'").fetchone()[0] == 50
    # the report reads it too
    r = run_cli("analyze", str(remote), "--x", "simulation.initial_roll_rad", "--y", "simulation.initial_pitch_rad")
    assert r.returncode == 0, r.stderr
    import json
    summary = json.loads((remote / "report" / "summary.json").read_text())
    assert summary["cases"] == 50 and sum(summary["by_exit_reason"].values()) == 50
    assert len(summary["heatmap"]["x_levels"]) == 5 and len(summary["heatmap"]["y_levels"]) == 5
    for name in summary["plots"]:
        assert (remote / "report" / name).stat().st_size > 0
    assert {"success_by_gait.png", "attitudes_closed_loop.png"} <= set(summary["plots"])


LONG = """\
[sweep]
seed = 9
batch_size = 1

[base.run]
duration_s = 30.0
reference = "hover"

[grid]
"plant.wind_enu_m_s[0]" = {linspace = [0.0, 2.0, 30]}
"""


def test_a_worker_killed_mid_sweep_loses_no_case(cluster, tmp_path):
    spec = _spec(tmp_path, LONG, "long.toml")
    out = tmp_path / "killed"
    sweep = subprocess.Popen([*CLI, "sweep", str(spec), "--out", str(out), "--scheduler", cluster.address,
                              "--progress", "never"], cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _wait_for(lambda: _parts(out) >= 2 or sweep.poll() is not None, "the first batches")
        done_at_kill = _parts(out)
        victim = cluster.workers.pop(0)
        _stop(victim)
        assert done_at_kill < 30, "the sweep ended before the worker was killed"
        stdout, stderr = sweep.communicate(timeout=SWEEP_TIMEOUT_S)
    finally:
        _stop(sweep)
        cluster.workers.append(cluster.add_worker())  # the fixture's cluster keeps two workers
    assert sweep.returncode == 0, stderr
    rows = _rows(out)
    assert len(rows) == 30 and len({r["case_id"] for r in rows}) == 30
    assert all(r["exit_reason"] == "COMPLETED" for r in rows)


def test_resume_after_sigint_skips_done_cases(tmp_path):
    # n cases of one simulated hour each (~2.5 s of a worker's time at batch_size 1, 2026-12): once one
    # is on disk the rest need ~7 s more of the worker, so the signal lands mid-sweep even when this
    # test process, or the sweep's own writing thread, is off the CPU for seconds beside two burners.
    # 10 cases of 300 s (0.2 s each once the kernel got 2.4x faster) left 1.6 s: the load test saw the
    # sweep end before the signal 2 times in 6 (exit 0 instead of 130).
    n = 4
    spec = _spec(tmp_path, LONG.replace("duration_s = 30.0", "duration_s = 3600.0")
                 .replace("linspace = [0.0, 2.0, 30]", f"linspace = [0.0, 2.0, {n}]"), "resume.toml")
    out = tmp_path / "resumed"
    sweep = subprocess.Popen([*CLI, "sweep", str(spec), "--out", str(out), "--workers", "1", "--progress", "never"],
                             cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    try:
        _wait_for(lambda: _parts(out) >= 1 or sweep.poll() is not None, "the first batch")
        sweep.send_signal(signal.SIGINT)
        stdout, stderr = sweep.communicate(timeout=UP_TIMEOUT_S)
    finally:
        _stop(sweep)
    assert sweep.returncode == 130 and "the same command resumes" in stdout, (stdout, stderr)
    first = _rows(out)
    assert 1 <= len(first) < n, "SIGINT came after the sweep ended" if len(first) == n else len(first)
    assert len({r["case_id"] for r in first}) == len(first)
    # a write SIGINT cut short is a dot-file, which no dataset reader sees (and the next run deletes)
    assert all(p.name.startswith(".") for p in (out / "results").iterdir() if p.suffix != ".parquet")
    r = run_cli("sweep", str(spec), "--out", str(out), "--workers", "1", "--progress", "never",
                timeout=SWEEP_TIMEOUT_S)
    assert r.returncode == 0, r.stderr
    assert f"{len(first)} of {n} cases already in" in r.stdout
    assert f"{n - len(first)} run now" in r.stdout
    rows = _rows(out)
    assert len(rows) == n and len({x["case_id"] for x in rows}) == n
    again = run_cli("sweep", str(spec), "--out", str(out), "--workers", "1", "--progress", "never")
    assert again.returncode == 0 and f"{n} of {n} cases already in" in again.stdout and "0 run now" in again.stdout


def test_another_spec_into_the_same_folder_is_refused(tmp_path):
    out = tmp_path / "one"
    a = _spec(tmp_path, LONG.replace("30.0", "0.2").replace(", 30]", ", 2]"), "a.toml")
    b = _spec(tmp_path, LONG.replace("30.0", "0.3").replace(", 30]", ", 2]"), "b.toml")
    assert run_cli("sweep", str(a), "--out", str(out), "--workers", "1", "--keep-tables").returncode == 0
    # --keep-tables: each case's state table, partitioned by case id, one dataset with the results
    import pyarrow as pa
    hive = ds.partitioning(pa.schema([("case_id", pa.string())]), flavor="hive")  # an id may be all digits
    tables = ds.dataset(out / "tables", format="parquet", partitioning=hive).to_table()
    ids = {r["case_id"] for r in _rows(out)}
    assert set(tables.column("case_id").to_pylist()) == ids and len(ids) == 2
    assert "err_m" in tables.column_names and tables.num_rows > 2
    r = run_cli("sweep", str(b), "--out", str(out), "--workers", "1")
    assert r.returncode == 2 and "holds the results of another spec" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_second_sweep_beside_a_busy_8787_says_nothing_of_it(tmp_path):
    # the scheduler's HTTP API wants 8787 by default; a sweep without --dashboard takes a free
    # loopback port instead of warning that "you already have a cluster running"
    holder = socket.socket()
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        holder.bind(("127.0.0.1", 8787))
        holder.listen()
    except OSError:  # something else holds it: the same condition
        pass
    try:
        spec = _spec(tmp_path, LONG.replace("30.0", "0.2").replace(", 30]", ", 2]"), "busy.toml")
        r = run_cli("sweep", str(spec), "--out", str(tmp_path / "busy"), "--workers", "1", "--progress", "never",
                    timeout=SWEEP_TIMEOUT_S)
    finally:
        holder.close()
    assert r.returncode == 0 and "2 run now" in r.stdout, r.stderr
    assert "8787" not in r.stderr and "already have a cluster" not in r.stderr, r.stderr
