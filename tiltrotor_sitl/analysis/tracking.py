"""Tracking metrics of a state table given as columns named as ``layout.LOG_COLUMNS`` (any
subset that carries time and error): the numbers ``simulate``, ``sweep`` and ``analyze`` print.

Pure, vectorised NumPy: no I/O, no clocks, no printing.  Kept apart from the gait geometry of
metrics.py (which names these too) so that ``simulate`` imports only this.  A 200-lap table is
1.26 M rows: nothing here copies a column that it does not have to.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

def finite_median(x: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array of finite numbers, to the bit (np.median's own path:
    the mean of the middle value or two of the partitioned array), without its NaN check, which
    imports ``numpy.ma`` (~20 ms of ``simulate``'s start-up, issue 14)."""
    n = x.size
    k = n // 2
    if n % 2:
        return float(np.mean(np.partition(x, k)[k:k + 1]))
    return float(np.mean(np.partition(x, (k - 1, k))[k - 1:k + 1]))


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
    if not keep.all():  # a copy only where something is dropped (a 200-lap table: 1.26 M rows)
        t, e = t[keep], e[keep]
    if t.size == 0:
        return []
    dt = finite_median(np.diff(t)) if t.size > 1 else 0.0  # the typical sampling interval
    n_complete = int(math.floor((t.max() + dt) / lap_s + 1e-9))
    if n_complete <= 0:
        return []
    lap = (t / lap_s).astype(np.int64)  # t >= 0: truncation is the floor
    sel = lap < n_complete
    if not sel.all():
        lap, e = lap[sel], e[sel]
    counts = np.bincount(lap, minlength=n_complete)
    sums = np.bincount(lap, weights=np.square(e), minlength=n_complete)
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


#: the keys of :func:`tracking_summary`, in its order
SUMMARY_KEYS = ("rows", "t_start_s", "t_end_s", "duration_s", "final_error_m", "lap_s", "lap_rms_m",
                "laps_complete", "last_lap_rms_m", "max_error_m", "max_error_after_first_lap_m", "rms_error_m",
                "last_lap_max_error_m", "saturated_rows", "saturated_rows_after_10s", "last_saturated_t_s",
                "min_det_ratio", "max_rotor_speed_rad_s", "min_rotor_speed_abs_rad_s", "max_rotor_step_rad_s",
                "lowest_z_m", "lowest_z_t_s")


def tracking_summary(table_columns: Mapping[str, Any], lap_s: float | None) -> dict[str, Any]:
    """The numbers a reader checks in a tracking run, from a state table by column name.

    Keys (None where the table lacks the columns, or the run is shorter than a lap):

    * ``rows``, ``t_start_s``, ``t_end_s``, ``duration_s``
    * ``final_error_m``: err_m of the last row
    * ``lap_s``, ``lap_rms_m`` (list, complete laps from t = 0), ``laps_complete``,
      ``last_lap_rms_m``: RMS error over the last complete lap, ``last_lap_max_error_m`` its largest
    * ``rms_error_m``: RMS error over the whole table
    * ``max_error_m``; ``max_error_after_first_lap_m``: the largest error from t = lap_s on
    * ``saturated_rows``: rows in which any rotor was clipped; ``last_saturated_t_s``;
      ``saturated_rows_after_10s``
    * ``min_det_ratio``: the smallest |det Delta| / |det Delta_hover| seen
    * ``max_rotor_speed_rad_s``, ``min_rotor_speed_abs_rad_s`` over all rotors;
      ``max_rotor_step_rad_s``: the largest change of one rotor's speed between consecutive rows
      (a jump in an input shows here; it scales with the row interval)
    * ``lowest_z_m``, ``lowest_z_t_s``: the lowest altitude and when (the start's dip)

    Plain floats and ints, so the result is JSON-ready."""
    cols = {k: np.asarray(v) for k, v in table_columns.items()}
    out: dict[str, Any] = {**dict.fromkeys(SUMMARY_KEYS), "rows": 0, "lap_rms_m": [], "laps_complete": 0,
                           "lap_s": None if lap_s is None else float(lap_s)}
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
        out["rms_error_m"] = float(np.sqrt(np.nanmean(np.square(err))))
        if t is not None and lap_s is not None:
            laps = lap_rms(t, err, lap_s)
            out["lap_rms_m"] = laps
            out["laps_complete"] = len(laps)
            out["last_lap_rms_m"] = laps[-1] if laps else None
            if laps:
                last = (t >= (len(laps) - 1) * lap_s) & (t < len(laps) * lap_s)
                out["last_lap_max_error_m"] = float(np.nanmax(err[last])) if np.any(last) else None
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
    rotors = [np.asarray(cols[f"rotor{i}_rad_s"], float) for i in range(1, 5) if f"rotor{i}_rad_s" in cols]
    if rotors:
        signed = np.stack(rotors)
        if n > 1:
            step = np.diff(signed, axis=1)
            out["max_rotor_step_rad_s"] = float(np.nanmax(np.abs(step, out=step)))
        speed = np.abs(signed, out=signed)  # in place: each temporary of a 200-lap table is 40 MB
        out["max_rotor_speed_rad_s"] = float(np.nanmax(speed))
        out["min_rotor_speed_abs_rad_s"] = float(np.nanmin(speed))
    if "z_m" in cols and t is not None:
        z = np.asarray(cols["z_m"], float)
        k = int(np.nanargmin(z))
        out["lowest_z_m"], out["lowest_z_t_s"] = float(z[k]), float(t[k])
    return out


def columns_of(table: np.ndarray, names) -> dict[str, np.ndarray]:
    """A (rows, n) table as a dict of named columns (``names`` as layout.LOG_COLUMNS)."""
    table = np.asarray(table)
    if table.ndim != 2 or table.shape[1] != len(names):
        raise ValueError(f"table of shape {table.shape} does not match {len(names)} column names")
    return {name: table[:, i] for i, name in enumerate(names)}
