"""Golden trajectories of the compiled core (core/backend.py: the C extension and the numba kernel.py), one lap per case.

The kernel may be rewritten for speed (issue 14), never for behaviour: tests/unit/test_kernel_golden.py
runs every case below on the current kernel and holds its trajectory within 1e-12 m of the one
recorded here.

Generated from commit 24ed106 (main, before the scalar rewrite of the step) by::

    cd <worktree> && PYTHONPATH=$PWD .venv/bin/python tests/support/kernel_golden.py

which rewrites ``tests/data/kernel_golden.npz`` (np.savez_compressed).  Regenerate only when the
behaviour of the core is meant to change, and say so in the commit.

Cases: every built-in gait (core/gait.py BUILTIN_GAITS) with the default configuration (the
``tuned`` preset), the ``paper`` preset (30 ms rotor lag, paper gains), the four gaits that
lose control with one spin sign per rotor (gait2, gait3 and their biased copies) again with
reversible motors (they fly on, most of them the whole lap), and two cases that reach the plant options
and the ground, which no preset flies: gyroscopic torque + drag + wind + rotor and tilt lags + a tilt
rate limit + acceleration feed-forward, and a take-off from a ground plane to a yawing, climbing
segment reference.  A case that fails (gait2: LOST_CONTROL) is recorded up to its failure, with its
named exit.

Per case the file holds the state table (layout.LOG_COLUMNS) at every 1 kHz step for the first
200 ms, then at 5 Hz (the decimation is the ``log_interval_us`` the kernel itself logs at, so the
rows are exact kernel output, not interpolated), the final state X, diagnostics D and counters C
at full precision, the exit reason, end time and counts.  5 Hz keeps the file small (~1.5 MB)
while a deviation of the maths anywhere in the lap still shows: the state is continuous, so a
change at one step moves every later sample.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
from pathlib import Path

import numpy as np

from tiltrotor_sitl.core import layout
from tiltrotor_sitl.core.events import SegmentReference
from tiltrotor_sitl.core.gait import BUILTIN_GAITS
from tiltrotor_sitl.core.params import SimConfig
from tiltrotor_sitl.core.presets import load_preset
from tiltrotor_sitl.core.sim import Simulation

GOLDEN_PATH = Path(__file__).resolve().parents[1] / "data" / "kernel_golden.npz"
#: one lap of the paper's circle (2 pi / 0.1 rad/s) in whole milliseconds, us
LAP_US = int(2 * math.pi / 0.1 * 1e6) // 1000 * 1000
#: the table's rows: every physics step over the first 200 ms (the spin-up transient, and all
#: of every run that loses control there), then one row per 200 steps to the end of the lap
DENSE_US, DENSE_INTERVAL_US, LOG_INTERVAL_US = 200_000, 1_000, 200_000


def _replace(config: SimConfig, **tables) -> SimConfig:
    """config with fields of its sub-tables replaced: _replace(c, plant={"drag_N_s_m": 0.1})."""
    return dataclasses.replace(config, **{k: dataclasses.replace(getattr(config, k), **v) for k, v in tables.items()})


def cases() -> dict[str, Simulation]:
    """name -> a fresh Simulation at t = 0 (the golden set)."""
    base = SimConfig()
    out = {f"gait:{name}": Simulation(base, gait=spec) for name, spec in BUILTIN_GAITS.items()}
    out["preset:paper"] = Simulation(load_preset("paper").config)
    reversible = _replace(base, limits={"reversible_motors": True})
    for name in ("gait2", "gait2-biased", "gait3", "gait3-biased"):  # they lose control with one spin sign
        out[f"gait:{name}+reversible"] = Simulation(reversible, gait=BUILTIN_GAITS[name])
    options = _replace(base, plant={"gyroscopic": True, "drag_N_s_m": 0.05, "wind_enu_m_s": (1.0, -0.5, 0.2),
                                    "rotor_time_constant_s": 0.02, "tilt_time_constant_s": 0.03,
                                    "tilt_rate_max_rad_s": 3.0},
                       controller={"feedforward_acceleration": True})
    out["plant-options"] = Simulation(options)
    ground = _replace(base, plant={"ground": True}, simulation={"initial_rotor_speed_rad_s": 0.0})
    out["ground-takeoff"] = Simulation(ground, reference=SegmentReference(
        position_enu_m=(1.0, -2.0, 3.0), velocity_enu_m_s=(0.0, 0.0, 0.02), yaw_rad=0.3, yaw_rate_rad_s=0.01))
    return out


def run_case(sim: Simulation) -> dict[str, np.ndarray]:
    dense = sim.run(DENSE_US, DENSE_INTERVAL_US)
    result = sim.run(LAP_US, LOG_INTERVAL_US) if not dense.exit_reason.failed else dense
    table = dense.table if result is dense else np.concatenate([dense.table, result.table[1:]])  # t = 200 ms once
    return {"table": table, "X": sim.X.copy(), "D": sim.D.copy(), "C": sim.C.copy(),
            "t_end_us": np.array(result.t_end_us), "exit": np.array(result.exit_reason.name),
            "saturated_steps": np.array(result.saturated_steps), "clamped_steps": np.array(result.clamped_steps)}


def main() -> None:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).parent).stdout.strip()
    arrays = {"commit": np.array(commit), "columns": np.array(layout.LOG_COLUMNS)}
    for name, sim in cases().items():
        for key, value in run_case(sim).items():
            arrays[f"{name}/{key}"] = value
        print(f"{name}: {arrays[f'{name}/exit']} at {arrays[f'{name}/t_end_us']} us, "
              f"{arrays[f'{name}/table'].shape[0]} rows")
    GOLDEN_PATH.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(GOLDEN_PATH, **arrays)
    print(f"wrote {GOLDEN_PATH} ({GOLDEN_PATH.stat().st_size} bytes) from {commit}")


if __name__ == "__main__":
    main()
