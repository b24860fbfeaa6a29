"""`tiltrotor-sitl simulate` end to end: the fixed start-up cost and what it leaves of the loop's speed
(issue 14 item 2; README "The paper's simulation").

Run: .venv/bin/python -m pytest -q -s tests/benchmarks/test_bench_startup.py

Each figure is a median over whole processes, the variants alternated round by round so a load
spike on the shared machine falls on all of them, each printed beside the same-run baselines
``python -c pass`` (the interpreter) and ``python -c 'import numpy'``, and each on both kernels
(core/backend.py: ``TILTROTOR_KERNEL=c``, the default, and ``TILTROTOR_KERNEL=numba``, the fallback):

* start-up: ``simulate --duration 0.01`` (one table row: the imports, the kernel's load -- for
  numba its first-use initialisation and cache load --, the files, the exit), and
  ``import numba`` alone; issue 14's goal: <= 0.3 s;
* two laps (the default run), median of 7, as x real time; goal >= 250x;
* 200 laps (12,566 sim s, 1.26 M table rows), with the CSV and with ``--no-csv``, median of 3;
  goal >= 1,000x.

With ``TILTROTOR_BENCH_BASELINE=/tmp/base`` (a checkout of the baseline, its C kernel built in place)
the C variants of ``simulate`` run for the baseline too, alternated in the same rounds, and a line
per variant gives both CPU medians and their ratio.

Each line gives the median wall time and the median CPU time (user + system) of the process, and
the speeds as sim s / wall and sim s / CPU: on a loaded machine (or at nice 19) the wall time
waits for the CPU, the CPU time much less, so the CPU figures are the ones to compare with the
goals.  No figure is asserted: a loaded 2-core machine moves them all.
"""

from __future__ import annotations

import math
import os
import resource
import statistics
import subprocess
import sys
import time

import pytest

LAP_S = 2 * math.pi / 0.1
PY = sys.executable


#: a checkout of the baseline (``git archive main | tar -x -C /tmp/base``, its C kernel built in
#: place): with it, the simulate variants run for it too, alternated with this tree's
BASELINE = os.environ.get("TILTROTOR_BENCH_BASELINE")


def _simulate(out, laps: float | None, *extra: str, kernel: str = "c",
              root: str | None = None) -> tuple[list[str], dict[str, str]]:
    """``simulate`` of this tree, or with ``root`` of the checkout there (its package first on the path)."""
    duration = ["--duration", f"{laps * LAP_S:.3f}"] if laps else ["--duration", "0.01"]
    env = dict(os.environ, TILTROTOR_KERNEL=kernel)
    py = [PY]
    if root:  # -P: the working directory (this tree) is not put first on sys.path
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])])
        py.append("-P")
    return [*py, "-m", "tiltrotor_sitl.cli", "simulate", *duration, "--out", str(out), *extra], env


def _with_baseline(commands: dict, mine: dict) -> dict:
    """``commands``, and for each of ``mine`` (name -> (out, laps, extra)) this tree's variant and,
    with BASELINE, the baseline's beside it."""
    for name, (out, laps, extra) in mine.items():
        commands[name] = _simulate(out, laps, *extra)
        if BASELINE:
            commands[f"{name} [baseline]"] = _simulate(f"{out}_base", laps, *extra, root=BASELINE)
    return commands


def _ratios(times: dict) -> None:
    """Each variant's median CPU time beside its baseline's, from the same run."""
    for name, t in times.items():
        base = times.get(f"{name} [baseline]")
        if base:
            print(f"[bench]   {name}: CPU {_cpu(t):.3f} s against the baseline's {_cpu(base):.3f} s "
                  f"(baseline / this tree = {_cpu(base) / _cpu(t):.2f})")


def _plain(*argv: str) -> tuple[list[str], dict[str, str]]:
    return [PY, *argv], dict(os.environ)


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _medians(commands: dict[str, tuple[list[str], dict[str, str]]],
             runs: int) -> dict[str, tuple[list[float], list[float]]]:
    """name -> (wall times, CPU times of the process: user + system, all its threads)."""
    times: dict[str, tuple[list[float], list[float]]] = {name: ([], []) for name in commands}
    for name, (cmd, env) in commands.items():  # warm the page cache and numba's cache
        subprocess.run(cmd, check=True, capture_output=True, env=env)
    for _ in range(runs):
        for name, (cmd, env) in commands.items():
            cpu0, t0 = _children_cpu_s(), time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, env=env)
            times[name][0].append(time.perf_counter() - t0)
            times[name][1].append(_children_cpu_s() - cpu0)
    return times


def _line(name: str, times: tuple[list[float], list[float]], sim_s: float | None = None) -> str:
    wall, cpu = statistics.median(times[0]), statistics.median(times[1])
    speed = f" ({sim_s / wall:,.0f}x real time)" if sim_s else ""
    cpu_speed = f" ({sim_s / cpu:,.0f}x real time)" if sim_s else ""
    return (f"[bench]   {name:<56} median CPU {cpu:.3f} s{cpu_speed}; wall {wall:7.3f} s{speed}  "
            f"(min CPU {min(times[1]):.3f}, n={len(times[0])})")


def _wall(times: tuple[list[float], list[float]]) -> float:
    return statistics.median(times[0])


def _cpu(times: tuple[list[float], list[float]]) -> float:
    return statistics.median(times[1])


@pytest.mark.timeout(1800)
def test_start_up_and_two_laps(tmp_path):
    commands = {
        "python -c pass": _plain("-c", "pass"),
        "python -c 'import numpy'": _plain("-c", "import numpy"),
        "python -c 'import numba'": _plain("-c", "import numba"),
    }
    _with_baseline(commands, {"simulate --duration 0.01 (start-up), C": (tmp_path / "s", None, ())})
    commands["simulate --duration 0.01 (start-up), numba"] = _simulate(tmp_path / "sn", None, kernel="numba")
    _with_baseline(commands, {"simulate, two laps (default), C": (tmp_path / "2", 2, ())})
    commands["simulate, two laps (default), numba"] = _simulate(tmp_path / "2n", 2, kernel="numba")
    times = _medians(commands, runs=7)
    print("\n[bench] `tiltrotor-sitl simulate` start-up and two laps, whole processes:")
    for name, t in times.items():
        print(_line(name, t, 2 * LAP_S if "two laps" in name else None))
    _ratios(times)
    start_c, start_n = (times[f"simulate --duration 0.01 (start-up), {k}"] for k in ("C", "numba"))
    numpy_ = times["python -c 'import numpy'"]
    print(f"[bench]   start-up CPU: C {_cpu(start_c):.3f} s, numba {_cpu(start_n):.3f} s "
          f"(C / numba = {_cpu(start_c) / _cpu(start_n):.2f}); C start-up / import numpy = "
          f"{_cpu(start_c) / _cpu(numpy_):.1f} (CPU), {_wall(start_c) / _wall(numpy_):.1f} (wall)")


@pytest.mark.timeout(3600)  # ~20 s a run on an idle machine, 4x that beside other jobs
def test_two_hundred_laps(tmp_path):
    commands = _with_baseline({"python -c 'import numpy'": _plain("-c", "import numpy")}, {
        "simulate, 200 laps (CSV + Parquet), C": (tmp_path / "a", 200, ()),
        "simulate, 200 laps --no-csv, C": (tmp_path / "b", 200, ("--no-csv",)),
    })
    commands["simulate, 200 laps --no-csv, numba"] = _simulate(tmp_path / "c", 200, "--no-csv", kernel="numba")
    times = _medians(commands, runs=int(os.environ.get("TILTROTOR_BENCH_RUNS", "3")))
    print("\n[bench] `tiltrotor-sitl simulate`, 200 laps (12,566 sim s, 100 Hz table), whole processes:")
    for name, t in times.items():
        print(_line(name, t, 200 * LAP_S if "200" in name else None))
    _ratios(times)
