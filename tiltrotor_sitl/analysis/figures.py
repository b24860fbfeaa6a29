"""Plots of any tracking state table (columns named as layout.LOG_COLUMNS).

Matplotlib is used through ``matplotlib.figure.Figure`` (the Agg canvas), never pyplot, so
nothing needs a display and no global figure state is kept.  ``simulate``'s tables, the logger's
``analyze`` and the paper's Figs. 9-11 (paper_figures.py) are all drawn by
:func:`plot_tracking_figures`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
from matplotlib.figure import Figure

from . import metrics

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
#: Fig. 9's spin-up panel spans this much of the start (a 30 ms rotor lag settles within it)
ROTOR_ZOOM_S = 0.5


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
    err = metrics._error_column(columns)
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
                          skipped: dict[str, str] | None = None, start_s: float | None = None) -> list[Path]:
    """Plot a tracking state table given as columns named as layout.LOG_COLUMNS.

    Writes ``<prefix><stem>.png`` into ``out_dir`` for each plot of TRACKING_PLOTS whose
    columns are present (``file_names`` overrides a plot's stem), and returns the paths.
    A plot whose columns are missing is skipped; ``skipped`` (if given) receives
    ``{plot: reason}``.  Plots:

    * trajectory: top view X-Y, the reference blue and the actual red (paper Fig. 10), and
      altitude Z over time if z_m / ref_z_m and t_s are present (x_m, y_m, ref_x_m, ref_y_m);
    * error: the error per axis over time (paper Fig. 11) and its norm on a log scale;
    * rotor_speeds: the signed rotor speeds (paper Fig. 9); with ``start_s``, a second row zooms
      on [0, start_s]: the rotor speeds and (if z_m is present) the altitude's dip and recovery;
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
        # below the axes: inside, "best" still covered the approach from the start (Fig. 10)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=3, frameon=False)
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
        norm = metrics._error_column(columns)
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
        w = [_col(columns, f"rotor{i}_rad_s") for i in range(1, 5)]
        # on plane A opposite rotors often run at the same speed: draw 3 and 4 dashed on top of
        # 1 and 2 and say so, or a reader sees two curves and wonders where the others went
        styles = (("-", 2.6), ("-", 2.6), ("--", 1.2), ("--", 1.2))
        start = start_s is not None and t.size > 1 and t[0] <= 0.0 < start_s
        fig = Figure(figsize=(10, 8.4) if start else (9, 4.8), layout="constrained")
        grid = fig.add_gridspec(2, 2) if start else fig.add_gridspec(1, 1)
        ax = fig.add_subplot(grid[0, :])
        if start:
            _start_transient_axes(fig, grid, t, w, columns, styles, start_s)
        for i, (c, (ls, lw)) in enumerate(zip(ROTOR_COLOURS, styles)):
            ax.plot(t, w[i], color=c, lw=lw, ls=ls, label=f"rotor {i + 1}")
        scale = max(float(np.max(np.abs(np.stack(w)))), 1.0)
        late = t >= min(10.0, 0.5 * float(t[-1]))  # after the take-off transient
        same = [f"{a + 1} and {b + 1}" for a, b in ((0, 2), (1, 3))
                if np.any(late) and np.max(np.abs(w[a][late] - w[b][late])) < 0.01 * scale]
        if same:
            ax.text(0.99, 0.40, "rotors " + ", ".join(same) + " coincide after 10 s (within 1 %)",
                    transform=ax.transAxes, ha="right", va="center", fontsize=9, color="0.3")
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
        ax.axhline(metrics.DEFAULT_DET_TOL, color="tab:red", ls="--", lw=1.0, label="singular threshold (1e-3)")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("decoupling margin (log)")
        ax.set_title("Decoupling margin" + suffix)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best")
        paths.append(_save(fig, path_of("decoupling_margin")))

    if "lap_rms" not in missing:
        laps = metrics.lap_rms(t, metrics._error_column(columns), lap_s)
        fig = Figure(figsize=(6, 4), layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
        if laps:
            # a linear scale from zero: bar heights compare as the numbers do (a log scale made
            # a 1.45x difference look like 15x); the values are written on the bars
            x = np.arange(1, len(laps) + 1)
            cm = np.asarray(laps) * 100.0
            bars = ax.bar(x, cm, color="tab:gray")
            ax.bar_label(bars, labels=[f"{v:.3g} cm" for v in cm], padding=2, fontsize=9)
            ax.set_ylim(0.0, 1.15 * float(cm.max()) if cm.max() > 0 else 1.0)
            ax.set_xticks(x)
        else:
            ax.text(0.5, 0.5, f"no complete lap of {lap_s:.2f} s", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(f"lap ({lap_s:.2f} s each)")
        ax.set_ylabel("RMS position error [cm]")
        ax.set_title("Per-lap RMS error" + suffix)
        ax.grid(True, axis="y", alpha=0.3)
        paths.append(_save(fig, path_of("lap_rms")))
    return paths


def _start_transient_axes(fig: Figure, grid, t, w, columns, styles, start_s: float) -> None:
    """The bottom row of Fig. 9: the first ROTOR_ZOOM_S of the rotor speeds (|varpi|, so the four
    spin-ups share one scale) and the first ``start_s`` seconds of the altitude."""
    zoom_s = min(ROTOR_ZOOM_S, start_s)
    spin = t <= zoom_s
    ax = fig.add_subplot(grid[1, 0])
    for i, (c, (ls, lw)) in enumerate(zip(ROTOR_COLOURS, styles)):
        ax.plot(t[spin], np.abs(w[i][spin]), color=c, lw=lw, ls=ls, marker=".", ms=3, label=f"rotor {i + 1}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|$\\varpi_i$| [rad/s]")
    ax.set_title(f"first {zoom_s:g} s: from {abs(w[0][0]):.0f} rad/s at t = 0 (dots: logged samples)", fontsize=10)
    early = t <= start_s
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8, ncols=2)
    if "z_m" not in columns:
        return
    z = _col(columns, "z_m")
    az = fig.add_subplot(grid[1, 1])
    if "ref_z_m" in columns:
        az.plot(t[early], 1e3 * _col(columns, "ref_z_m")[early], color=REF_COLOUR, lw=2.0, label="reference")
    az.plot(t[early], 1e3 * z[early], color=TRAJ_COLOUR, lw=1.5, label="tilt-rotor")
    k = int(np.argmin(np.where(early, z, np.inf)))
    az.plot(t[k], 1e3 * z[k], "v", color=TRAJ_COLOUR, ms=7, label=f"lowest: {1e3 * z[k]:.3g} mm at {t[k]:.2f} s")
    az.set_xlabel("time [s]")
    az.set_ylabel("Z (up) [mm]")
    az.set_title("altitude: the vehicle sinks, then climbs back", fontsize=10)
    az.grid(True, alpha=0.3)
    az.legend(loc="lower right", fontsize=8)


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
