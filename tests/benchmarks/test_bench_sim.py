"""Speed of the headless 1 kHz plant + gait + controller.

Run: .venv/bin/python -m pytest -s tests/benchmarks/test_bench_sim.py
(`make bench` runs every benchmark; it installs the [bench] extra, i.e. RotorPy.)

Figures, each printed:
* the simulate loop (Simulation.run with its default 100 Hz state table), as a median
  of 5 runs of the paper's two-lap scenario;
* `tiltrotor-sitl simulate` end to end as a user runs it (process start, numba cache
  load, the run, CSV + Parquet + summary), median of 5 runs, for two laps and for
  twenty laps (start-up is a fixed ~1 s, so long runs approach the loop's rate);
* the cost of one ``Simulation.snapshot()`` and one ``step()`` while hovering (what the
  service pays per loop iteration at --speedup max), best of 7 batches;
* RotorPy flying its circle at sim_rate=1000 on the same machine, side by side with
  ours over the same simulated time, and the ratio.
"""

import math
import statistics
import subprocess
import sys
import time

import numpy as np
import pytest

from tiltrotor_sitl.core.sim import Simulation

TWO_LAPS_US = int(4 * math.pi / 0.1 * 1e6) // 1000 * 1000


def _median_rtf(fn, sim_s, runs=5):
    rtfs = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        rtfs.append(sim_s / (time.perf_counter() - t0))
    return statistics.median(rtfs), rtfs


def test_simulate_loop_real_time_factor():
    Simulation().run(1_000_000, 10_000)  # load the numba cache outside the timing
    med, all_ = _median_rtf(lambda: Simulation().run(TWO_LAPS_US, 10_000), TWO_LAPS_US / 1e6)
    print(f"\n[bench] simulate loop (1 kHz physics, 100 Hz table), paper scenario 2 laps: "
          f"median {med:.0f}x real time over 5 runs ({', '.join(f'{r:.0f}' for r in all_)})")
    assert med > 0


def test_snapshot_and_step_cost():
    from tiltrotor_sitl.core.events import SegmentReference
    sim = Simulation(reference=SegmentReference(position_enu_m=(0.0, 0.0, 3.0)))
    sim.advance(20_000)  # airborne, sensors running

    def per_call_us(fn, n=20_000):
        best = math.inf
        for _ in range(7):
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            best = min(best, (time.perf_counter() - t0) / n * 1e6)
        return best
    snap_us, step_us = per_call_us(sim.snapshot), per_call_us(sim.step)
    print(f"\n[bench] Simulation.snapshot(): {snap_us:.2f} us; step() (one physics step + snapshot): "
          f"{step_us:.2f} us (best of 7 batches of 20000, hovering)")
    assert snap_us > 0


@pytest.mark.parametrize("laps", [2, 20])
def test_simulate_cli_end_to_end(tmp_path, laps):
    duration = laps * 2 * math.pi / 0.1
    cmd = [sys.executable, "-m", "tiltrotor_sitl.cli", "simulate", "--duration", f"{duration:.3f}",
           "--out", str(tmp_path), "--progress", "never"]
    subprocess.run(cmd, check=True, capture_output=True)  # warm the page cache
    med, all_ = _median_rtf(lambda: subprocess.run(cmd, check=True, capture_output=True), duration)
    print(f"\n[bench] `tiltrotor-sitl simulate` end to end, {laps} laps ({duration:.0f} sim s, 100 Hz table, "
          f"CSV + Parquet): median {med:.0f}x real time over 5 runs ({', '.join(f'{r:.0f}' for r in all_)})")


def test_against_rotorpy_side_by_side():
    rotorpy = pytest.importorskip("rotorpy", reason="pip install -e '.[bench]' for the RotorPy comparison")
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.world import World

    sim_s = 5.0
    f = 0.1 / (2 * math.pi)  # the paper's 0.1 rad/s circle of radius 5 m
    traj = ThreeDCircularTraj(center=np.zeros(3), radius=np.array([5.0, 5.0, 0.0]), freq=np.array([f, f, 0.0]))
    x0 = {"x": traj.update(0.0)["x"], "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]), "w": np.zeros(3),
          "wind": np.zeros(3), "rotor_speeds": np.ones(4) * 1788.53}
    env = Environment(vehicle=Multirotor(quad_params, initial_state=x0), controller=SE3Control(quad_params),
                      trajectory=traj, sim_rate=1000, world=World.empty((-10, 10, -10, 10, -10, 10)))
    t0 = time.perf_counter()
    env.run(t_final=sim_s, terminate=False)
    rotorpy_rtf = sim_s / (time.perf_counter() - t0)

    Simulation().run(1_000_000, 10_000)
    ours, _ = _median_rtf(lambda: Simulation().run(int(sim_s * 1e6), 10_000), sim_s)
    print(f"\n[bench] RotorPy {getattr(rotorpy, '__version__', '')} circle at sim_rate=1000: {rotorpy_rtf:.2f}x real time; "
          f"tiltrotor-sitl over the same {sim_s:.0f} sim s: {ours:.0f}x; ratio {ours / rotorpy_rtf:.0f}x")
