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
* the core's ns per 1 kHz step over a lap on each kernel (core/backend.py: the C extension and
  the numba kernel), with RotorPy flying its circle at sim_rate=1000 as the baseline, the three
  alternated run by run (7 each), in CPU time of this process (``time.process_time``: the
  machine is shared and a benchmark may run at nice 19, so wall time waits for the CPU), with
  the wall-time figures beside them; the ratios of the medians.
"""

import importlib.metadata
import math
import statistics
import subprocess
import sys
import time

import numpy as np
import pytest

from tiltrotor_sitl.core import backend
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


def _rotorpy_circle():
    """RotorPy's Crazyflie flying the paper's circle (r = 5 m, 0.1 rad/s) with its SE3 controller at
    sim_rate=1000: a fresh Environment (RotorPy keeps its state in it)."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.world import World

    f = 0.1 / (2 * math.pi)
    traj = ThreeDCircularTraj(center=np.zeros(3), radius=np.array([5.0, 5.0, 0.0]), freq=np.array([f, f, 0.0]))
    x0 = {"x": traj.update(0.0)["x"], "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]), "w": np.zeros(3),
          "wind": np.zeros(3), "rotor_speeds": np.ones(4) * 1788.53}
    return Environment(vehicle=Multirotor(quad_params, initial_state=x0), controller=SE3Control(quad_params),
                       trajectory=traj, sim_rate=1000, world=World.empty((-10, 10, -10, 10, -10, 10)))


def test_core_step_ns_against_rotorpy():
    """ns per 1 kHz step of the core (Simulation.run over one lap of the paper's circle with the
    default configuration and the 100 Hz state table, i.e. the simulate loop) on every kernel this
    installation has, and RotorPy at sim_rate=1000 as the baseline, alternated run by run (7 each)
    so the load of the shared machine falls on all; medians of CPU time (and of wall time), and
    the ratios of the medians.  Issue 14's goal: <= 500 ns (>= 2,000x real time)."""
    pytest.importorskip("rotorpy", reason="pip install -e '.[bench]' for the RotorPy comparison")
    lap_us = int(2 * math.pi / 0.1 * 1e6) // 1000 * 1000
    steps = lap_us // 1000
    rotorpy_s = 1.0
    kernels = backend.available()
    chosen = backend.BACKEND
    cpu_ns = {b: [] for b in kernels}
    wall_ns = {b: [] for b in kernels}
    rotorpy_cpu, rotorpy_wall = [], []
    try:
        for b in kernels:  # load the numba cache (and the extension) outside the timing
            backend.select(b)
            Simulation().run(1_000_000, 10_000)
        for _ in range(7):
            for b in kernels:
                backend.select(b)
                sim = Simulation()
                c0, t0 = time.process_time(), time.perf_counter()
                sim.run(lap_us, 10_000)
                cpu_ns[b].append((time.process_time() - c0) / steps * 1e9)
                wall_ns[b].append((time.perf_counter() - t0) / steps * 1e9)
            env = _rotorpy_circle()
            c0, t0 = time.process_time(), time.perf_counter()
            env.run(t_final=rotorpy_s, terminate=False)
            rotorpy_cpu.append(rotorpy_s / (time.process_time() - c0))
            rotorpy_wall.append(rotorpy_s / (time.perf_counter() - t0))
    finally:
        backend.select(chosen)
    med_rotorpy_cpu, med_rotorpy_wall = statistics.median(rotorpy_cpu), statistics.median(rotorpy_wall)
    print(f"\n[bench] core, 1 kHz step (plant + gait + controller + 100 Hz table), one lap of the paper circle, "
          f"7 runs per variant alternated; RotorPy {importlib.metadata.version('rotorpy')} circle at sim_rate=1000: "
          f"median {med_rotorpy_cpu:.2f}x real time in CPU time ({med_rotorpy_wall:.2f}x wall)")
    for b in kernels:
        ns, wall = statistics.median(cpu_ns[b]), statistics.median(wall_ns[b])
        rtf = 1e6 / ns  # 1000 steps per simulated second
        print(f"[bench]   {b.value:>5} kernel: median {ns:.0f} ns/step CPU = {rtf:,.0f}x real time "
              f"({', '.join(f'{v:.0f}' for v in cpu_ns[b])}); wall {wall:.0f} ns; "
              f"{rtf / med_rotorpy_cpu:,.0f}x RotorPy (CPU), {1e6 / wall / med_rotorpy_wall:,.0f}x (wall)")
    if len(kernels) == 2:
        c, nb = (statistics.median(cpu_ns[b]) for b in (backend.Backend.C, backend.Backend.NUMBA))
        print(f"[bench]   C kernel / numba kernel, CPU per step: {c / nb:.2f} (numba {nb / c:.2f}x the C time)")
    assert all(statistics.median(v) > 0 for v in cpu_ns.values())
