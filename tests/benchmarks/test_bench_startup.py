"""`tiltrotor-sitl simulate` end to end: the fixed start-up cost and what it leaves of the loop's speed
(issue 14 item 2; README "The paper's simulation").

Run: .venv/bin/python -m pytest -q -s tests/benchmarks/test_bench_startup.py

Each figure is a median of wall times of whole processes, the variants alternated round by
round so a load spike on the shared machine falls on all of them, each printed beside the
same-run baselines ``python -c pass`` (the interpreter) and ``python -c 'import numpy'``:

* start-up: ``simulate --duration 0.01`` (one table row: the imports, numba's first-use
  initialisation and cache load, the files, the exit), and ``import numba`` alone;
* two laps (the default run), median of 7, as x real time;
* 200 laps (12,566 sim s, 1.26 M table rows), with the CSV and with ``--no-csv``, median of 3.

Each line gives the median wall time and the median CPU time (user + system) of the process:
on a loaded machine the wall time waits for the CPU, the CPU time much less.  No figure is
asserted: a loaded 2-core machine moves them all.
"""

from __future__ import annotations

import math
import resource
import statistics
import subprocess
import sys
import time

import pytest

LAP_S = 2 * math.pi / 0.1
PY = sys.executable


def _simulate(out, laps: float | None, *extra: str) -> list[str]:
    duration = ["--duration", f"{laps * LAP_S:.3f}"] if laps else ["--duration", "0.01"]
    return [PY, "-m", "tiltrotor_sitl.cli", "simulate", *duration, "--out", str(out), *extra]


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _medians(commands: dict[str, list[str]], runs: int) -> dict[str, tuple[list[float], list[float]]]:
    """name -> (wall times, CPU times of the process: user + system, all its threads)."""
    times: dict[str, tuple[list[float], list[float]]] = {name: ([], []) for name in commands}
    for name, cmd in commands.items():  # warm the page cache and numba's cache
        subprocess.run(cmd, check=True, capture_output=True)
    for _ in range(runs):
        for name, cmd in commands.items():
            cpu0, t0 = _children_cpu_s(), time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times[name][0].append(time.perf_counter() - t0)
            times[name][1].append(_children_cpu_s() - cpu0)
    return times


def _line(name: str, times: tuple[list[float], list[float]], sim_s: float | None = None) -> str:
    wall, cpu = statistics.median(times[0]), statistics.median(times[1])
    speed = f", {sim_s / wall:,.0f}x real time" if sim_s else ""
    return (f"[bench]   {name:<36} median {wall:7.3f} s wall{speed}; CPU {cpu:.3f} s  "
            f"(min wall {min(times[0]):.3f}, n={len(times[0])})")


def _wall(times: tuple[list[float], list[float]]) -> float:
    return statistics.median(times[0])


@pytest.mark.timeout(1800)
def test_start_up_and_two_laps(tmp_path):
    commands = {
        "python -c pass": [PY, "-c", "pass"],
        "python -c 'import numpy'": [PY, "-c", "import numpy"],
        "python -c 'import numba'": [PY, "-c", "import numba"],
        "simulate --duration 0.01 (start-up)": _simulate(tmp_path / "s", None),
        "simulate, two laps (default)": _simulate(tmp_path / "2", 2),
    }
    times = _medians(commands, runs=7)
    print("\n[bench] `tiltrotor-sitl simulate` start-up and two laps, whole processes:")
    for name, t in times.items():
        print(_line(name, t, 2 * LAP_S if "two laps" in name else None))
    start, numpy_ = _wall(times["simulate --duration 0.01 (start-up)"]), _wall(times["python -c 'import numpy'"])
    print(f"[bench]   start-up over the bare interpreter {start - _wall(times['python -c pass']):.3f} s; "
          f"start-up / import numpy = {start / numpy_:.1f}; "
          f"two laps / start-up = {_wall(times['simulate, two laps (default)']) / start:.2f}")


@pytest.mark.timeout(3600)  # ~20 s a run on an idle machine, 4x that beside other jobs
def test_two_hundred_laps(tmp_path):
    commands = {
        "python -c 'import numpy'": [PY, "-c", "import numpy"],
        "simulate, 200 laps (CSV + Parquet)": _simulate(tmp_path / "a", 200),
        "simulate, 200 laps --no-csv": _simulate(tmp_path / "b", 200, "--no-csv"),
    }
    times = _medians(commands, runs=3)
    print("\n[bench] `tiltrotor-sitl simulate`, 200 laps (12,566 sim s, 100 Hz table), whole processes:")
    for name, t in times.items():
        print(_line(name, t, 200 * LAP_S if "200" in name else None))
