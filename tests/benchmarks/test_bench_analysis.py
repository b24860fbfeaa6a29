"""Analysis speed: the two colour map on 1000 x 1000 in < 1 s, the unacceptable set
of a gait (200 instants x 1441 roll values) in < 0.5 s.  Medians of 5 runs, printed.

Run: .venv/bin/python -m pytest -s tests/benchmarks/test_bench_analysis.py"""

from __future__ import annotations

import statistics
import time

import numpy as np

from tiltrotor_sitl.analysis import metrics as analysis
from tiltrotor_sitl.core import gait
from tiltrotor_sitl.core.params import VehicleParams

V = VehicleParams()


def _median_s(fn, runs: int = 5) -> float:
    fn()  # warm: numba's cached gait kernel loads on the first call
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def test_colour_map_1000x1000_under_1_s():
    def run():
        cm = analysis.colour_map_grid(V, n=1000)
        # touch every output grid, so nothing lazy is timed away
        return sum(float(np.sum(a)) for a in cm.alpha4_rad.values()) + float(np.sum(cm.residual_positive))

    s = _median_s(run)
    print(f"\ncolour map 1000 x 1000 (2 signs x 2 colours + residual sign + curve): median {s * 1e3:.1f} ms")
    assert s < 1.0


def test_unacceptable_set_200x1441_under_half_a_second():
    spec = gait.get_gait("gait2-biased")

    def run():
        u = analysis.unacceptable_attitudes(spec, V, n_instants=200, n_roll=1441)
        assert u.theta_rad.shape == (200, 1441)
        return u

    s = _median_s(run)
    print(f"\nunacceptable attitudes 200 instants x 1441 roll values (gait2-biased): median {s * 1e3:.1f} ms")
    assert s < 0.5
