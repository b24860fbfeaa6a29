"""What a Dask worker runs: a batch of cases, each in-process on one :class:`Simulation`, each
summarised by :func:`analysis.metrics.tracking_summary` (the numbers ``simulate`` prints).

A case that raises becomes a row with ``exit_reason = "ERROR"`` and the error's one line; the
batch goes on.  The worker's kernel (core/backend.py: the C extension, or the numba fallback's cache)
is loaded once, by :class:`WarmKernels` (a Dask worker plugin) when the worker joins, so no case
pays for it.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..analysis.metrics import tracking_summary
from ..core import layout
from ..core.scenario import LAP_S, ReferenceKind, reference_of
from ..core.sim import Simulation
from ..errors import REASON_MAX_CHARS
from .cases import Case

#: the exit reason of a case whose run raised (the others are core.snapshot.ExitReason names)
ERROR = "ERROR"
#: the metric columns of a result row, after case_id, seed and the swept inputs (one definition)
METRICS: tuple[tuple[str, str], ...] = (
    ("exit_reason", "string"), ("error", "string"), ("failure_detail", "string"),
    ("t_end_s", "float64"), ("first_saturation_s", "float64"), ("lost_control_s", "float64"),
    ("last_lap_rms_m", "float64"), ("last_lap_max_error_m", "float64"),
    ("rms_error_m", "float64"), ("max_error_m", "float64"), ("final_error_m", "float64"),
    ("laps_complete", "int64"), ("saturated_steps", "int64"), ("min_det_ratio", "float64"),
    ("wall_s", "float64"),
)


def _s(t_us: int | None) -> float | None:
    return None if t_us is None else t_us / 1e6


def run_case(case: Case, keep_table: bool = False) -> tuple[dict[str, Any], np.ndarray | None]:
    """(row, state table or None): one case, never raising."""
    wall0 = time.perf_counter()
    row: dict[str, Any] = {name: None for name, _ in METRICS}
    table = None
    try:
        config, run = case.config, case.run
        dt_us = config.simulation.dt_us
        interval_us = int(round(1e6 / run.log_rate_hz))  # a whole number of steps (cases.resolve checked)
        until_us = int(round(run.duration_s * 1e6))
        until_us -= until_us % dt_us
        sim = Simulation(config, reference=reference_of(ReferenceKind(run.reference)))
        result = sim.run(until_us, interval_us)
        cols = {name: result.table[:, i] for i, name in enumerate(layout.LOG_COLUMNS)}
        summary = tracking_summary(cols, LAP_S)
        row.update({k: summary.get(k) for k in ("last_lap_rms_m", "last_lap_max_error_m", "rms_error_m",
                                                 "max_error_m", "final_error_m", "laps_complete", "min_det_ratio")})
        row.update(exit_reason=result.exit_reason.name, failure_detail=result.failure_detail or None,
                   t_end_s=result.t_end_us / 1e6, first_saturation_s=_s(result.first_saturation_us),
                   lost_control_s=_s(result.lost_control_us), saturated_steps=result.saturated_steps)
        table = result.table if keep_table else None
    except Exception as exc:  # a bad case is an outcome, recorded; the sweep goes on
        row.update(exit_reason=ERROR, error=f"{type(exc).__name__}: {exc}"[:REASON_MAX_CHARS])
    row["wall_s"] = time.perf_counter() - wall0
    return {"case_id": case.case_id, "seed": case.seed, **case.inputs, **row}, table


def run_batch(cases: list[Case], keep_tables: bool = False) -> list[tuple[dict[str, Any], np.ndarray | None]]:
    return [run_case(c, keep_tables) for c in cases]


def warm_kernels() -> None:
    """Load (or compile, once per machine: numba's cache=True) every kernel entry point."""
    sim = Simulation()
    sim.run(20_000, 10_000)
    sim.advance(2)


try:  # the plugin type is Dask's; the runner itself works without it (the bare-loop benchmark)
    from distributed.diagnostics.plugin import WorkerPlugin
except ImportError:  # pragma: no cover
    WorkerPlugin = object


class WarmKernels(WorkerPlugin):
    """Warms each worker's numba kernels as it joins the cluster (and any worker that joins later)."""

    name = "tiltrotor-sitl-warm-kernels"

    def setup(self, worker) -> None:
        warm_kernels()
