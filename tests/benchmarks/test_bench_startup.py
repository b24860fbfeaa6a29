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

No figure is asserted: a loaded 2-core machine moves them all.
"""

from __future__ import annotations

import math
import statistics
import subprocess
import sys
import time

LAP_S = 2 * math.pi / 0.1
PY = sys.executable


def _simulate(out, laps: float | None, *extra: str) -> list[str]:
    duration = ["--duration", f"{laps * LAP_S:.3f}"] if laps else ["--duration", "0.01"]
    return [PY, "-m", "tiltrotor_sitl.cli", "simulate", *duration, "--out", str(out), *extra]


def _medians(commands: dict[str, list[str]], runs: int) -> dict[str, list[float]]:
    walls: dict[str, list[float]] = {name: [] for name in commands}
    for name, cmd in commands.items():  # warm the page cache and numba's cache
        subprocess.run(cmd, check=True, capture_output=True)
    for _ in range(runs):
        for name, cmd in commands.items():
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            walls[name].append(time.perf_counter() - t0)
    return walls


def _line(name: str, walls: list[float], sim_s: float | None = None) -> str:
    med = statistics.median(walls)
    speed = f", {sim_s / med:,.0f}x real time" if sim_s else ""
    return f"[bench]   {name:<34} median {med:7.3f} s{speed}  (min {min(walls):.3f}, n={len(walls)})"


def test_start_up_and_two_laps(tmp_path):
    commands = {
        "python -c pass": [PY, "-c", "pass"],
        "python -c 'import numpy'": [PY, "-c", "import numpy"],
        "python -c 'import numba'": [PY, "-c", "import numba"],
        "simulate --duration 0.01 (start-up)": _simulate(tmp_path / "s", None),
        "simulate, two laps (default)": _simulate(tmp_path / "2", 2),
    }
    walls = _medians(commands, runs=7)
    print("\n[bench] `tiltrotor-sitl simulate` start-up and two laps, whole processes:")
    for name, w in walls.items():
        print(_line(name, w, 2 * LAP_S if "two laps" in name else None))
    base = statistics.median(walls["python -c pass"])
    print(f"[bench]   start-up over the bare interpreter: "
          f"{statistics.median(walls['simulate --duration 0.01 (start-up)']) - base:.3f} s; "
          f"two laps / start-up = {statistics.median(walls['simulate, two laps (default)']) / statistics.median(walls['simulate --duration 0.01 (start-up)']):.2f}")


def test_two_hundred_laps(tmp_path):
    commands = {
        "python -c 'import numpy'": [PY, "-c", "import numpy"],
        "simulate, 200 laps (CSV + Parquet)": _simulate(tmp_path / "a", 200),
        "simulate, 200 laps --no-csv": _simulate(tmp_path / "b", 200, "--no-csv"),
    }
    walls = _medians(commands, runs=3)
    print("\n[bench] `tiltrotor-sitl simulate`, 200 laps (12,566 sim s, 100 Hz table), whole processes:")
    for name, w in walls.items():
        print(_line(name, w, 200 * LAP_S if "200" in name else None))
