"""Sweep throughput on Dask: 2 workers against 1 on the same 200-case spec (target >= 1.8x), and
the per-case overhead of the sweep against a bare in-process loop over the same cases
(target < 10%).

Run: PYTHONPATH=$PWD .venv/bin/python -m pytest -s tests/benchmarks/test_bench_sweep.py

Each sweep runs on a LocalCluster already up and warmed (``run_sweep(scheduler=...)``), so the
figures are the steady state a long sweep sees: scheduling, shipping the cases, the runs,
returning the rows and writing one Parquet file per batch.  The cluster's start (a few seconds,
once per sweep) is printed apart.  The overhead is given twice: against the bare loop (timed
apart, so a loaded machine moves it either way), and against the sum of the cases' own run
times measured on the worker in the same sweep (what the sweep adds around them: scheduling,
shipping, writing).  On a machine shared with other work the figures are noisy;
they are printed, not asserted.
"""

from __future__ import annotations

import time

import pyarrow.dataset as ds

from tiltrotor_sitl.sweep.cases import resolve
from tiltrotor_sitl.sweep.engine import run_sweep
from tiltrotor_sitl.sweep.runner import WarmKernels, run_case, warm_kernels
from tiltrotor_sitl.sweep.spec import read_spec

SPEC = """\
[sweep]
seed = 1

[base.run]
duration_s = 60.0
reference = "circle"

[grid]
gait = ["gait1", "gait3"]
"plant.wind_enu_m_s[0]" = {linspace = [0.0, 2.0, 10]}
"controller.kp_xy_1_s2" = {linspace = [3.0, 5.0, 10]}
"""


def _timed_sweep(spec, cases, out, n_workers: int) -> tuple[float, float]:
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        client.register_plugin(WarmKernels(), name=WarmKernels.name)
        client.wait_for_workers(n_workers)
        up = time.perf_counter() - t0
        t1 = time.perf_counter()
        run_sweep(spec, cases, out, scheduler=cluster.scheduler_address, progress="never", say=lambda s: None)
        return up, time.perf_counter() - t1


def _case_seconds(out) -> float:
    """The sum of the cases' own run times (wall_s, measured on the worker around the run)."""
    return sum(ds.dataset(out / "results", format="parquet").to_table(columns=["wall_s"]).column("wall_s").to_pylist())


def test_sweep_scaling_and_overhead(tmp_path):
    path = tmp_path / "bench.toml"
    path.write_text(SPEC)
    spec = read_spec(path)
    cases = resolve(spec)
    assert len(cases) == 200
    warm_kernels()
    t0 = time.perf_counter()
    for c in cases:
        run_case(c)
    bare = time.perf_counter() - t0
    up1, one = _timed_sweep(spec, cases, tmp_path / "one", 1)
    up2, two = _timed_sweep(spec, cases, tmp_path / "two", 2)
    inner = _case_seconds(tmp_path / "one")
    print(f"\n[bench] 200 cases of 60 s: bare in-process loop {bare:.2f} s ({200 / bare:.1f} cases/s)")
    print(f"[bench] sweep, 1 worker: {one:.2f} s ({200 / one:.1f} cases/s), overhead vs the bare loop "
          f"{(one - bare) / bare:+.1%} (cluster start {up1:.1f} s, not counted); against the cases' own run time "
          f"on the worker ({inner:.2f} s) {(one - inner) / inner:+.1%}, {(one - inner) / 200 * 1e3:.1f} ms a case")
    print(f"[bench] sweep, 2 workers: {two:.2f} s ({200 / two:.1f} cases/s), speed-up over 1 worker "
          f"{one / two:.2f}x (cluster start {up2:.1f} s, not counted)")
    assert one > 0 and two > 0
