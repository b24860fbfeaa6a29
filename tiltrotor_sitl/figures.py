"""The paper's figures (PNG) and the plots of any tracking state table.

Matplotlib is used through ``matplotlib.figure.Figure`` (the Agg canvas), never pyplot, so
nothing needs a display and no global figure state is kept.

What each figure shows
----------------------
* ``fig02_colour_map_positive.png`` / ``fig03_colour_map_negative.png`` (paper Figs. 2-3):
  the Two Color Map for a positive / negative residual D_z.  Top: alpha3 and alpha4 over the
  (alpha1, alpha2) square [-pi, pi]^2 as 3-D point clouds, blue points for the blue
  (alpha3, alpha4), red for the red: each colour's alpha3 lies on one plane (alpha3 = alpha1,
  or alpha1 +- pi, wrapped), and each colour's alpha4 on pieces of the planes alpha4 = alpha2
  and alpha2 +- pi.  Bottom: heat maps of the blue and red alpha4 (a cyclic colour scale, as
  angles wrap), with the residual-sign curve tan a1 - tan a2 = 2 K_m/(K_f L) in black and the
  straight lines where plane A's other residual factors vanish dashed: alpha4 jumps by pi
  across them, which is why a continuous gait may not cross them.
* ``fig04_gaits.png``: Gaits 1-3 in the (alpha1, alpha2) plane (with direction arrows and the
  residual-sign curve), drawn in their colour (Gait 1 blue, Gaits 2 and 3 red), and below each
  its alpha3 and alpha4 over one period.
* ``fig05/06/07_unacceptable_gaitN.png`` (paper Figs. 5-7): the unacceptable attitudes in the
  (phi, theta) plane, the union over one period of the curves det Delta = 0 (model-notes §5):
  red for the gait, blue for its biased version (alpha3, alpha4 scaled to 0.8).  The on-surface
  gaits have no such curve, which the panel says in words.  The dashed square is |phi|,
  |theta| <= 80 deg; the legend gives the acceptable fraction of that square.
* ``fig08_gait1_period.png``: Gait 1's four tilts over its first period.
* ``fig09_rotor_speeds.png``, ``fig10_trajectory.png``, ``fig11_error.png`` (paper Figs. 9-11):
  the Gait 1 tracking run of the paper's scenario (circle of radius 5 m at 0.1 rad/s, start at
  the origin at rest with |varpi| = 300 rad/s, zero reference acceleration, two laps, logged at
  100 Hz): signed rotor speeds; the trajectory (red) against the reference circle (blue), top
  view and altitude; the position error per axis (the paper's "dynamic state error") and its
  norm on a log scale.
* ``fig12_tracking_outcomes.png``: the error norm of every tracking run of ``summary.json``
  (Gait 1 paper setting and full feed-forward; Gaits 2 and 3 with sign-fixed and with reversible
  motors); a failed run ends in a cross labelled with its exit reason.
* ``gait1_tilts.png``, ``gait1_decoupling_margin.png``, ``gait1_lap_rms.png``: the remaining
  plots of :func:`plot_tracking_figures` for the same run.

Definitions
-----------
* **Colours** [model-notes §4]: for a chosen residual sign every (alpha1, alpha2) has two robust
  (alpha3, alpha4); blue is the one with alpha3 = alpha1, red the one with alpha3 = alpha1 + pi.
* **Acceptable fraction** (analysis.acceptable_fraction): the share of a 161 x 161 grid (1 deg)
  of the square |phi|, |theta| <= 80 deg whose attitudes keep det Delta of one sign with
  |det Delta| / |det Delta_hover| > 1e-3 (the controller's singular threshold) at every one of
  200 instants of the gait period.  An attitude where det Delta crosses or touches zero at some
  instant is unacceptable.  ``summary.json`` also gives it for |phi|, |theta| <= 89 deg.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from matplotlib.figure import Figure

from . import analysis

#: the plots of plot_tracking_figures: key -> (default file stem, columns it needs)
TRACKING_PLOTS: dict[str, tuple[str, tuple[str, ...]]] = {
    "trajectory": ("trajectory", ("x_m", "y_m", "ref_x_m", "ref_y_m")),
    "error": ("error", ("t_s",)),  # and err_x/y/z_m or err_m (or positions + references)
    "rotor_speeds": ("rotor_speeds", ("t_s", "rotor1_rad_s", "rotor2_rad_s", "rotor3_rad_s", "rotor4_rad_s")),
    "tilts": ("tilts", ("t_s", "tilt1_rad", "tilt2_rad", "tilt3_rad", "tilt4_rad")),
    "decoupling_margin": ("decoupling_margin", ("t_s", "det_ratio")),
    "lap_rms": ("lap_rms", ("t_s",)),  # and an error column, and lap_s
}

REF_COLOUR = "tab:blue"
TRAJ_COLOUR = "tab:red"
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")
ROTOR_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
DPI = 110


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    return path


def _col(cols: Mapping[str, Any], name: str) -> np.ndarray:
    return np.asarray(cols[name], dtype=float)


def _error_axes(cols: Mapping[str, Any]) -> dict[str, np.ndarray] | None:
    """Per-axis error (reference - actual), from err_*_m or from the positions."""
    out = {}
    for a in ("x", "y", "z"):
        if f"err_{a}_m" in cols:
            out[a] = _col(cols, f"err_{a}_m")
        elif f"{a}_m" in cols and f"ref_{a}_m" in cols:
            out[a] = _col(cols, f"ref_{a}_m") - _col(cols, f"{a}_m")
    return out or None


def missing_tracking_plots(columns: Mapping[str, Any], lap_s: float | None = None) -> dict[str, str]:
    """The plots plot_tracking_figures would skip for these columns, with the reason."""
    missing = {}
    for key, (_, need) in TRACKING_PLOTS.items():
        absent = [c for c in need if c not in columns]
        if absent:
            missing[key] = "missing column(s) " + ", ".join(absent)
    err = analysis._error_column(columns)
    if "error" not in missing and err is None and _error_axes(columns) is None:
        missing["error"] = "no error column (err_m, err_x/y/z_m, or positions with references)"
    if "lap_rms" not in missing:
        if err is None:
            missing["lap_rms"] = "no error column"
        elif lap_s is None:
            missing["lap_rms"] = "no lap length given (lap_s)"
    return missing


def plot_tracking_figures(columns: Mapping[str, Any], out_dir, prefix: str = "", lap_s: float | None = None,
                          *, file_names: Mapping[str, str] | None = None, title: str = "",
                          skipped: dict[str, str] | None = None) -> list[Path]:
    """Plot a tracking state table given as columns named as kernel.LOG_COLUMNS.

    Writes ``<prefix><stem>.png`` into ``out_dir`` for each plot of TRACKING_PLOTS whose
    columns are present (``file_names`` overrides a plot's stem), and returns the paths.
    A plot whose columns are missing is skipped; ``skipped`` (if given) receives
    ``{plot: reason}``.  Plots:

    * trajectory: top view X-Y, the reference blue and the actual red (paper Fig. 10), and
      altitude Z over time if z_m / ref_z_m and t_s are present (x_m, y_m, ref_x_m, ref_y_m);
    * error: the error per axis over time (paper Fig. 11) and its norm on a log scale;
    * rotor_speeds: the signed rotor speeds (paper Fig. 9);
    * tilts: the four tilt angles;
    * decoupling_margin: |det Delta| / |det Delta_hover| (log scale), with the rows where a
      rotor was clipped marked (if ``saturated`` is present);
    * lap_rms: the RMS error of each complete lap (needs ``lap_s``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = {k: v[0] for k, v in TRACKING_PLOTS.items()}
    names.update(file_names or {})
    missing = missing_tracking_plots(columns, lap_s)
    if skipped is not None:
        skipped.clear()
        skipped.update(missing)
    suffix = f" - {title}" if title else ""
    paths: list[Path] = []
    t = _col(columns, "t_s") if "t_s" in columns else None

    def path_of(key: str) -> Path:
        return out / f"{prefix}{names[key]}.png"

    if "trajectory" not in missing:
        has_z = t is not None and "z_m" in columns
        fig = Figure(figsize=(11, 5) if has_z else (6, 5.5), layout="constrained")
        ax = fig.add_subplot(1, 2, 1) if has_z else fig.add_subplot(1, 1, 1)
        ax.plot(_col(columns, "ref_x_m"), _col(columns, "ref_y_m"), color=REF_COLOUR, lw=2.0, label="reference")
        ax.plot(_col(columns, "x_m"), _col(columns, "y_m"), color=TRAJ_COLOUR, lw=1.0, label="tilt-rotor")
        ax.plot(_col(columns, "x_m")[:1], _col(columns, "y_m")[:1], "o", color=TRAJ_COLOUR, ms=5, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("X (east) [m]")
        ax.set_ylabel("Y (north) [m]")
        ax.set_title("Trajectory, top view" + suffix)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
        if has_z:
            az = fig.add_subplot(1, 2, 2)
            if "ref_z_m" in columns:
                az.plot(t, _col(columns, "ref_z_m"), color=REF_COLOUR, lw=2.0, label="reference")
            az.plot(t, _col(columns, "z_m"), color=TRAJ_COLOUR, lw=1.0, label="tilt-rotor")
            az.set_xlabel("time [s]")
            az.set_ylabel("Z (up) [m]")
            az.set_title("Altitude")
            az.grid(True, alpha=0.3)
            az.legend(loc="best")
        paths.append(_save(fig, path_of("trajectory")))

    if "error" not in missing:
        per_axis = _error_axes(columns)
        norm = analysis._error_column(columns)
        fig = Figure(figsize=(9, 6.5), layout="constrained")
        ax = fig.add_subplot(2, 1, 1)
        if per_axis:
            for (a, e), c in zip(per_axis.items(), AXIS_COLOURS):
                ax.plot(t, e, color=c, lw=1.0, label=f"{a.upper()}_ref - {a.upper()}")
        elif norm is not None:
            ax.plot(t, norm, color="k", lw=1.0, label="|error|")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel("position error [m]")
        ax.set_title("Dynamic state error (reference - actual)" + suffix)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
        ax2 = fig.add_subplot(2, 1, 2, sharex=ax)
        if norm is not None:
            ax2.semilogy(t, np.maximum(norm, 1e-6), color="k", lw=1.0, label="|error|")
            if lap_s:
                for k in range(1, int(t[-1] // lap_s) + 1):
                    ax2.axvline(k * lap_s, color="0.5", ls=":", lw=1.0)
                ax2.plot([], [], color="0.5", ls=":", label="end of a lap")
            ax2.legend(loc="best")
        ax2.set_xlabel("time [s]")
        ax2.set_ylabel("|error| [m] (log)")
        ax2.grid(True, which="both", alpha=0.3)
        paths.append(_save(fig, path_of("error")))

    if "rotor_speeds" not in missing:
        fig = Figure(figsize=(9, 4.8), layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
        for i, c in zip(range(1, 5), ROTOR_COLOURS):
            ax.plot(t, _col(columns, f"rotor{i}_rad_s"), color=c, lw=1.0, label=f"rotor {i}")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("rotor speed $\\varpi_i$ [rad/s] (signed)")
        ax.set_title("Angular velocity of the propellers" + suffix)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="center right", ncols=2)
        paths.append(_save(fig, path_of("rotor_speeds")))

    if "tilts" not in missing:
        paths.append(_save(_tilts_figure(t, [_col(columns, f"tilt{i}_rad") for i in range(1, 5)],
                                         "Tilt angles" + suffix), path_of("tilts")))

    if "decoupling_margin" not in missing:
        fig = Figure(figsize=(9, 4.2), layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
        r = np.maximum(_col(columns, "det_ratio"), 1e-8)
        ax.semilogy(t, r, color="k", lw=1.0, label="$|\\det\\Delta| / |\\det\\Delta_{hover}|$")
        if "saturated" in columns:
            sat = _col(columns, "saturated") > 0.5
            if np.any(sat):
                ax.semilogy(t[sat], r[sat], "|", color="tab:orange", ms=8, label="a rotor clipped")
        ax.axhline(analysis.DEFAULT_DET_TOL, color="tab:red", ls="--", lw=1.0, label="singular threshold (1e-3)")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("decoupling margin (log)")
        ax.set_title("Decoupling margin" + suffix)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best")
        paths.append(_save(fig, path_of("decoupling_margin")))

    if "lap_rms" not in missing:
        laps = analysis.lap_rms(t, analysis._error_column(columns), lap_s)
        fig = Figure(figsize=(6, 4), layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
        if laps:
            x = np.arange(1, len(laps) + 1)
            ax.bar(x, laps, color="tab:gray")
            ax.set_yscale("log")
            for xi, v in zip(x, laps):
                ax.annotate(f"{v * 100:.3g} cm", (xi, v), ha="center", va="bottom", fontsize=9)
            ax.set_xticks(x)
        else:
            ax.text(0.5, 0.5, f"no complete lap of {lap_s:.2f} s", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(f"lap ({lap_s:.2f} s each)")
        ax.set_ylabel("RMS position error [m] (log)")
        ax.set_title("Per-lap RMS error" + suffix)
        ax.grid(True, axis="y", which="both", alpha=0.3)
        paths.append(_save(fig, path_of("lap_rms")))
    return paths


def _tilts_figure(t: np.ndarray, tilts: list[np.ndarray], title: str) -> Figure:
    """Four stacked panels (alpha1..alpha4 share their x axis; on plane A pairs coincide,
    so one panel each keeps every curve visible)."""
    fig = Figure(figsize=(8, 7), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    for i, (ax, a) in enumerate(zip(axes, tilts)):
        ax.plot(t, a, color=ROTOR_COLOURS[i], lw=1.5)
        ax.set_ylabel(f"$\\alpha_{i + 1}$ [rad]")
        ax.grid(True, alpha=0.3)
        lo, hi = float(np.min(a)), float(np.max(a))
        pad = max(0.1 * (hi - lo), 0.02)
        ax.set_ylim(lo - pad, hi + pad)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    return fig
