"""Analysis: tracking metrics, the Two Color Map, unacceptable attitudes, acceptable fractions.

Pure, vectorised NumPy: no I/O, no clocks, no printing.  The figures (figures.py) and
the ``simulate`` / ``analyze`` commands are built on these functions.

* :func:`lap_rms`, :func:`tracking_summary`: metrics of a state table given as columns
  named as ``kernel.LOG_COLUMNS`` (any subset that carries time and error).
* :func:`colour_map_grid`: the data of paper Figs. 2-3.
* :func:`unacceptable_attitudes`: the singular set of a gait in the (phi, theta) plane,
  model-notes §5 (paper Figs. 5-7).
* :func:`acceptable_fraction`: the share of the (phi, theta) square where det Delta
  keeps one sign and stays away from zero over a whole gait period.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

# --------------------------------------------------------------------- tracking metrics


def _sample_interval_s(t_s: np.ndarray) -> float:
    """The typical sampling interval of a time column (median spacing; 0 for < 2 samples)."""
    if t_s.size < 2:
        return 0.0
    return float(np.median(np.diff(t_s)))


def lap_rms(t_s, err_m, lap_s: float) -> list[float]:
    """RMS of ``err_m`` over each complete lap [k lap_s, (k+1) lap_s), k = 0, 1, ..., from t = 0.

    A lap counts as complete when the samples reach to within one sampling interval of its
    end (a table logged every 10 ms over 2 laps of 62.83 s ends at 125.66 s, which
    completes the second lap).  Samples before t = 0 are ignored.  Laps with no sample
    (a gap in a log) are skipped."""
    t = np.asarray(t_s, dtype=float).ravel()
    e = np.asarray(err_m, dtype=float).ravel()
    if t.shape != e.shape:
        raise ValueError(f"t_s and err_m differ in length ({t.size} vs {e.size})")
    if not (math.isfinite(lap_s) and lap_s > 0):
        raise ValueError(f"lap_s must be a finite number > 0, got {lap_s!r}")
    keep = (t >= 0.0) & np.isfinite(t) & np.isfinite(e)
    t, e = t[keep], e[keep]
    if t.size == 0:
        return []
    dt = _sample_interval_s(t)
    n_complete = int(math.floor((t.max() + dt) / lap_s + 1e-9))
    if n_complete <= 0:
        return []
    lap = np.floor(t / lap_s).astype(np.int64)
    sel = lap < n_complete
    counts = np.bincount(lap[sel], minlength=n_complete)
    sums = np.bincount(lap[sel], weights=e[sel] ** 2, minlength=n_complete)
    return [float(math.sqrt(s / c)) for s, c in zip(sums, counts) if c > 0]


def _error_column(cols: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """err_m, or its norm from err_x/y/z_m, or from the positions and references."""
    if "err_m" in cols:
        return np.asarray(cols["err_m"], float)
    axes = ("x", "y", "z")
    if all(f"err_{a}_m" in cols for a in axes):
        return np.sqrt(sum(np.asarray(cols[f"err_{a}_m"], float) ** 2 for a in axes))
    if all(f"{a}_m" in cols and f"ref_{a}_m" in cols for a in axes):
        return np.sqrt(sum((np.asarray(cols[f"ref_{a}_m"], float) - np.asarray(cols[f"{a}_m"], float)) ** 2
                           for a in axes))
    return None


def tracking_summary(table_columns: Mapping[str, Any], lap_s: float | None) -> dict[str, Any]:
    """The numbers a reader checks in a tracking run, from a state table by column name.

    Keys (None where the table lacks the columns, or the run is shorter than a lap):

    * ``rows``, ``t_start_s``, ``t_end_s``, ``duration_s``
    * ``final_error_m``: err_m of the last row
    * ``lap_s``, ``lap_rms_m`` (list, complete laps from t = 0), ``laps_complete``,
      ``last_lap_rms_m``: RMS error over the last complete lap
    * ``max_error_m``; ``max_error_after_first_lap_m``: the largest error from t = lap_s on
    * ``saturated_rows``: rows in which any rotor was clipped; ``last_saturated_t_s``;
      ``saturated_rows_after_10s``
    * ``min_det_ratio``: the smallest |det Delta| / |det Delta_hover| seen
    * ``max_rotor_speed_rad_s``, ``min_rotor_speed_abs_rad_s`` over all rotors

    Plain floats and ints, so the result is JSON-ready."""
    cols = {k: np.asarray(v) for k, v in table_columns.items()}
    out: dict[str, Any] = {"rows": 0, "t_start_s": None, "t_end_s": None, "duration_s": None,
                           "final_error_m": None, "lap_s": None if lap_s is None else float(lap_s),
                           "lap_rms_m": [], "laps_complete": 0, "last_lap_rms_m": None,
                           "max_error_m": None, "max_error_after_first_lap_m": None,
                           "saturated_rows": None, "saturated_rows_after_10s": None,
                           "last_saturated_t_s": None, "min_det_ratio": None,
                           "max_rotor_speed_rad_s": None, "min_rotor_speed_abs_rad_s": None}
    t = np.asarray(cols["t_s"], float) if "t_s" in cols else None
    n = len(t) if t is not None else (len(next(iter(cols.values()))) if cols else 0)
    out["rows"] = int(n)
    if n == 0:
        return out
    if t is not None:
        out["t_start_s"], out["t_end_s"] = float(t[0]), float(t[-1])
        out["duration_s"] = float(t[-1] - t[0])
    err = _error_column(cols)
    if err is not None:
        out["final_error_m"] = float(err[-1])
        out["max_error_m"] = float(np.nanmax(err))
        if t is not None and lap_s is not None:
            laps = lap_rms(t, err, lap_s)
            out["lap_rms_m"] = laps
            out["laps_complete"] = len(laps)
            out["last_lap_rms_m"] = laps[-1] if laps else None
            late = t >= lap_s
            if np.any(late):
                out["max_error_after_first_lap_m"] = float(np.nanmax(err[late]))
    if "saturated" in cols:
        sat = np.asarray(cols["saturated"], float) > 0.5
        out["saturated_rows"] = int(np.count_nonzero(sat))
        if t is not None:
            out["saturated_rows_after_10s"] = int(np.count_nonzero(sat & (t >= 10.0)))
            out["last_saturated_t_s"] = float(t[sat][-1]) if np.any(sat) else None
    if "det_ratio" in cols:
        out["min_det_ratio"] = float(np.nanmin(np.asarray(cols["det_ratio"], float)))
    rotors = [np.abs(np.asarray(cols[f"rotor{i}_rad_s"], float)) for i in range(1, 5) if f"rotor{i}_rad_s" in cols]
    if rotors:
        r = np.stack(rotors)
        out["max_rotor_speed_rad_s"] = float(np.nanmax(r))
        out["min_rotor_speed_abs_rad_s"] = float(np.nanmin(r))
    return out


def columns_of(table: np.ndarray, names) -> dict[str, np.ndarray]:
    """A (rows, n) table as a dict of named columns (``names`` as kernel.LOG_COLUMNS)."""
    table = np.asarray(table)
    if table.ndim != 2 or table.shape[1] != len(names):
        raise ValueError(f"table of shape {table.shape} does not match {len(names)} column names")
    return {name: table[:, i] for i, name in enumerate(names)}
