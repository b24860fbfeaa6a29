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
        w = [_col(columns, f"rotor{i}_rad_s") for i in range(1, 5)]
        # on plane A opposite rotors often run at the same speed: draw 3 and 4 dashed on top of
        # 1 and 2 and say so, or a reader sees two curves and wonders where the others went
        styles = (("-", 2.6), ("-", 2.6), ("--", 1.2), ("--", 1.2))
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


# --------------------------------------------------------------------- the paper's figures
PAPER_RADIUS_M = 5.0
PAPER_OMEGA_RAD_S = 0.1
PAPER_LAP_S = 2.0 * math.pi / PAPER_OMEGA_RAD_S
#: two laps of the paper's circle (4 pi / 0.1 s), on the microsecond clock
PAPER_DURATION_US = int(round(2 * PAPER_LAP_S * 1e6)) // 1000 * 1000
LOG_INTERVAL_US = 10_000  # 100 Hz
COLOUR_MAP_N = 1000
ACCEPT_LIMIT_DEG = 80.0
ACCEPT_WIDE_LIMIT_DEG = 89.0
GAIT_NAMES = ("gait1", "gait2", "gait3")
GAIT_TITLES = {"gait1": "Gait 1", "gait2": "Gait 2", "gait3": "Gait 3"}
PLOT_COLOUR = {"blue": "tab:blue", "red": "tab:red"}


def tracking_runs(config) -> dict[str, Any]:
    """The tracking runs behind summary.json: name -> SimConfig."""
    c = config
    ff = dataclasses.replace(c, controller=dataclasses.replace(c.controller, feedforward_acceleration=True))
    runs = {"gait1_paper": dataclasses.replace(c, gait="gait1"),
            "gait1_feedforward": dataclasses.replace(ff, gait="gait1")}
    for g in ("gait2", "gait3"):
        runs[f"{g}_sign_fixed"] = dataclasses.replace(
            c, gait=g, limits=dataclasses.replace(c.limits, reversible_motors=False))
        runs[f"{g}_reversible"] = dataclasses.replace(
            c, gait=g, limits=dataclasses.replace(c.limits, reversible_motors=True))
    return runs


def _run(config):
    from . import kernel
    from .sim import CircleReference, Simulation

    sim = Simulation(config, reference=CircleReference(PAPER_RADIUS_M, PAPER_OMEGA_RAD_S))
    result = sim.run(PAPER_DURATION_US, LOG_INTERVAL_US)
    cols = analysis.columns_of(result.table, kernel.LOG_COLUMNS)
    s = analysis.tracking_summary(cols, PAPER_LAP_S)
    s.update({"gait": sim.gait.name,
              "feedforward_acceleration": config.controller.feedforward_acceleration,
              "reversible_motors": config.limits.reversible_motors,
              "exit_reason": result.exit_reason.name, "exit_message": result.exit_reason.value,
              "failed": result.exit_reason.failed, "t_end_s": result.t_end_us / 1e6,
              "saturated_steps": result.saturated_steps, "reference_clamped_steps": result.clamped_steps,
              "gait_warnings": list(result.gait_check.warnings),
              "gait_predicts_saturation": result.gait_check.predicts_saturation})
    return cols, s


def _colour_map_figure(cm: analysis.ColourMapGrid, sign: int) -> Figure:
    n = cm.alpha1_rad.size
    step = max(1, n // 22)
    a1 = cm.alpha1_rad[::step]
    a2 = cm.alpha2_rad[::step]
    A1, A2 = np.meshgrid(a1, a2)
    word = "positive" if sign > 0 else "negative"
    fig = Figure(figsize=(12, 10.5), layout="constrained")
    fig.suptitle(f"Two Color Map with {word} residual ($D_z {'>' if sign > 0 else '<'} 0$): "
                 f"the two robust $(\\alpha_3, \\alpha_4)$ of every $(\\alpha_1, \\alpha_2)$", fontsize=13)
    for j, (which, data) in enumerate((("3", cm.alpha3_rad), ("4", cm.alpha4_rad))):
        ax = fig.add_subplot(2, 2, j + 1, projection="3d")
        for colour in analysis.COLOURS:
            z = data[(sign, colour)][::step, ::step]
            ax.scatter(A1.ravel(), A2.ravel(), z.ravel(), s=4, color=PLOT_COLOUR[colour], depthshade=False,
                       label=f"{colour} $\\alpha_{which}$")
        ax.set_xlabel("$\\alpha_1$ [rad]")
        ax.set_ylabel("$\\alpha_2$ [rad]")
        ax.set_zlabel(f"$\\alpha_{which}$ [rad]")
        ax.set_title(f"$\\alpha_{which}$: each colour lies on planes" + (" (wrapped to $[-\\pi, \\pi)$)"))
        # alpha3 depends on alpha1 only and alpha4 on alpha2 only: look nearly along the other axis,
        # so each plane is seen almost edge-on as a thin band
        ax.view_init(elev=14, azim=-75 if which == "3" else -12)
        ax.legend(loc="upper left", markerscale=3)
    ext = [cm.alpha1_rad[0], cm.alpha1_rad[-1], cm.alpha2_rad[0], cm.alpha2_rad[-1]]
    for j, colour in enumerate(analysis.COLOURS):
        ax = fig.add_subplot(2, 2, 3 + j)
        im = ax.imshow(cm.alpha4_rad[(sign, colour)], origin="lower", extent=ext, cmap="twilight",
                       vmin=-math.pi, vmax=math.pi, interpolation="nearest", aspect="equal")
        ax.plot(cm.curve_alpha1_rad, cm.curve_alpha2_rad, color="k", lw=2.0,
                label=f"residual-sign curve: tan$\\alpha_1$ - tan$\\alpha_2$ = {cm.curve_slope:.4f}")
        for i, x in enumerate(cm.tilt_lines_alpha1_rad):
            ax.axvline(x, color="k", ls="--", lw=1.2,
                       label="residual zero: $\\alpha_1 = \\gamma \\pm \\pi/2$, $\\alpha_2 = -\\gamma \\pm \\pi/2$"
                       if i == 0 else None)
        for y in cm.tilt_lines_alpha2_rad:
            ax.axhline(y, color="k", ls="--", lw=1.2)
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.set_xlabel("$\\alpha_1$ [rad]")
        ax.set_ylabel("$\\alpha_2$ [rad]")
        rule = "$\\alpha_3 = \\alpha_1$" if colour == "blue" else "$\\alpha_3 = \\alpha_1 + \\pi$"
        ax.set_title(f"{colour} $\\alpha_4$ ({rule}); $\\alpha_4$ jumps by $\\pi$ across the black lines",
                     color=PLOT_COLOUR[colour], fontsize=10.5)
        cb = fig.colorbar(im, ax=ax, shrink=0.85)
        cb.set_label(f"{colour} $\\alpha_4$ [rad]")
        cb.set_ticks([-math.pi, -math.pi / 2, 0, math.pi / 2, math.pi], labels=["-π", "-π/2", "0", "π/2", "π"])
        if j == 0:
            ax.legend(loc="lower left", fontsize=8, framealpha=0.9)
    return fig


def _gaits_figure(specs, vehicle) -> Figure:
    from .gait import alpha_at

    # a square view around every path, with room for the residual-sign curve nearby
    paths = [alpha_at(spec, np.linspace(0.0, spec.period_s, 801), vehicle)[0] for spec in specs]
    lim = max(0.3, max(float(np.abs(a[:, :2]).max()) for a in paths) + 0.15)
    cx, cy = analysis.residual_sign_curve(vehicle, lim_rad=lim + 0.2)
    fig = Figure(figsize=(13, 8), layout="constrained")
    fig.suptitle("The three gaits: $(\\alpha_1, \\alpha_2)$ paths (top) and their $(\\alpha_3, \\alpha_4)$ "
                 "over one period (bottom)", fontsize=13)
    axes = fig.subplots(2, len(specs))
    for k, spec in enumerate(specs):
        colour = PLOT_COLOUR[spec.colour]
        t = np.linspace(0.0, spec.period_s, 801)
        alpha, _ = alpha_at(spec, t, vehicle)
        ax = axes[0, k]
        ax.plot(cx, cy, color="k", lw=1.5, label="residual-sign curve")
        ax.plot(alpha[:, 0], alpha[:, 1], color=colour, lw=2.5, label=f"{GAIT_TITLES[spec.name]} ({spec.colour})")
        for i in range(50, 800, 100):  # direction arrows along the path (away from the corners)
            ax.annotate("", xy=(alpha[i + 12, 0], alpha[i + 12, 1]), xytext=(alpha[i, 0], alpha[i, 1]),
                        arrowprops=dict(arrowstyle="-|>", color=colour, lw=1.5, mutation_scale=16))
        ax.plot(alpha[0, 0], alpha[0, 1], "o", color="k", ms=6, label="t = 0")
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel("$\\alpha_1$ [rad]")
        ax.set_ylabel("$\\alpha_2$ [rad]")
        ax.set_title(f"{GAIT_TITLES[spec.name]}: {spec.colour} $(\\alpha_3, \\alpha_4)$, "
                     f"period {spec.period_s:g} s", color=colour)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
        b = axes[1, k]
        b.plot(t, alpha[:, 2], color=colour, lw=2.0, label="$\\alpha_3$")
        b.plot(t, alpha[:, 3], color=colour, lw=2.0, ls="--", label="$\\alpha_4$")
        b.set_xlabel("time [s]")
        b.set_ylabel("tilt [rad]")
        lo, hi = float(alpha[:, 2:].min()), float(alpha[:, 2:].max())
        b.set_ylim(lo - 0.05, hi + 0.05)
        b.set_title("$\\alpha_3 = \\alpha_1, \\alpha_4 = \\alpha_2$" if spec.colour == "blue"
                    else "$\\alpha_3 = \\alpha_1 + \\pi, \\alpha_4 = \\alpha_2 + \\pi$ (rotors 3, 4 turned over)",
                    fontsize=10)
        b.grid(True, alpha=0.3)
        b.legend(loc="upper right")
    return fig


def _unacceptable_figure(spec, biased, vehicle, fractions) -> Figure:
    fig = Figure(figsize=(7.5, 7), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    for s, colour in ((biased, "tab:blue"), (spec, "tab:red")):
        u = analysis.unacceptable_attitudes(s, vehicle)
        label = f"{GAIT_TITLES.get(s.name, s.name.replace('-biased', '').replace('gait', 'biased Gait '))}"
        f80, f89 = fractions[s.name]
        label = f"{label}: acceptable {100 * f80:.1f} % of the dashed square, {100 * f89:.1f} % of ±89°"
        if u.empty:
            ax.plot([], [], color=colour, lw=2, label=label)
            continue
        ph = np.degrees(u.phi_rad)
        th = np.degrees(u.theta_rad)
        # one polyline per instant; NaN (|theta| >= 90 deg) breaks it
        ax.plot(ph.T, th.T, color=colour, lw=0.6, alpha=0.6)
        for x in np.degrees(u.line_phi_rad[np.isfinite(u.line_phi_rad)]):
            ax.axvline(x, color=colour, lw=0.6, alpha=0.6)
        ax.plot([], [], color=colour, lw=2, label=label)
    lim = ACCEPT_LIMIT_DEG
    ax.plot([-lim, lim, lim, -lim, -lim], [-lim, -lim, lim, lim, -lim], color="k", ls="--", lw=1.0,
            label=f"|$\\phi$|, |$\\theta$| ≤ {lim:g}°")
    if analysis.unacceptable_attitudes(spec, vehicle).empty:
        ax.text(0.5, 0.5, f"{GAIT_TITLES[spec.name]} (on the gait surface, $D_x = D_y = 0$):\n"
                "det Δ ≠ 0 at every |φ| < 90° and every θ — no red curve", ha="center", va="center",
                transform=ax.transAxes, color="tab:red", fontsize=11,
                bbox=dict(facecolor="white", edgecolor="tab:red", alpha=0.85))
    ax.set_xlim(-90, 90)
    ax.set_ylim(-90, 90)
    ax.set_aspect("equal")
    ax.set_xticks(np.arange(-90, 91, 30))
    ax.set_yticks(np.arange(-90, 91, 30))
    ax.set_xlabel("roll $\\phi$ [deg]")
    ax.set_ylabel("pitch $\\theta$ [deg]")
    ax.set_title(f"Unacceptable attitudes (det Δ = 0 over one period): {GAIT_TITLES[spec.name]} red, "
                 f"biased {GAIT_TITLES[spec.name]} blue", fontsize=10.5)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=9)
    return fig


def _outcomes_figure(runs: dict[str, tuple[dict, dict]]) -> Figure:
    fig = Figure(figsize=(10, 5.5), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    colours = {"gait1_paper": "tab:blue", "gait1_feedforward": "tab:cyan", "gait2_sign_fixed": "tab:red",
               "gait2_reversible": "tab:orange", "gait3_sign_fixed": "darkred", "gait3_reversible": "tab:pink"}
    for name, (cols, s) in runs.items():
        t, e = cols["t_s"], np.maximum(analysis._error_column(cols), 1e-6)
        rms = s["last_lap_rms_m"]
        tail = f"last-lap RMS {100 * rms:.3g} cm" if rms is not None else f"{s['exit_reason']} at {s['t_end_s']:.2f} s"
        ls = "--" if "reversible" in name or "feedforward" in name else "-"
        ax.semilogy(t, e, color=colours.get(name), lw=1.3, ls=ls, label=f"{name}: {tail}")
        if s["failed"]:
            ax.semilogy(t[-1:], e[-1:], "x", color=colours.get(name), ms=12, mew=2.5)
    ax.set_xscale("symlog", linthresh=10.0)
    ticks = [0, 2, 4, 6, 8, 10, 20, 50, 100]
    ax.set_xticks(ticks, labels=[str(x) for x in ticks])
    ax.set_xlabel("time [s] (linear to 10 s, then log)")
    ax.set_ylabel("|position error| [m] (log)")
    ax.set_title("Tracking outcomes on the paper's circle (x: the run stopped with the named exit reason)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper right", fontsize=9,
              title="the reversible red gaits track like gait1_paper: their curves overlay it", title_fontsize=8)
    return fig


def make_figures(out_dir, config=None, progress: Callable[[str], None] | None = None) -> dict:
    """Regenerate the paper's figures as PNG in ``out_dir`` and write ``summary.json``
    (the numbers behind each figure).  Returns the summary.  See the module docstring for
    what each figure shows."""
    from .gait import alpha_at, get_gait
    from .params import SimConfig

    config = config or SimConfig()
    vehicle = config.vehicle
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda text: None)
    files: dict[str, str] = {}

    # Figs. 2-3: the colour maps
    say("colour maps (Figs. 2-3)")
    cm = analysis.colour_map_grid(vehicle, COLOUR_MAP_N)
    for sign, fname in ((1, "fig02_colour_map_positive.png"), (-1, "fig03_colour_map_negative.png")):
        _save(_colour_map_figure(cm, sign), out / fname)
        files[fname] = f"Two Color Map with {'positive' if sign > 0 else 'negative'} residual (paper Fig. {2 if sign > 0 else 3})"
    colour_summary = {
        "grid_n": COLOUR_MAP_N, "lim_rad": math.pi,
        "residual_curve": "tan(alpha1) - tan(alpha2) = 2 K_m / (K_f L)",
        "residual_curve_slope": cm.curve_slope, "gamma_rad": vehicle.gamma_rad,
        "other_residual_zero_lines_alpha1_rad": list(cm.tilt_lines_alpha1_rad),
        "other_residual_zero_lines_alpha2_rad": list(cm.tilt_lines_alpha2_rad),
        "positive_residual_share_of_grid": float(np.mean(cm.residual_positive)),
        "blue_alpha3": "alpha1", "red_alpha3": "alpha1 + pi (wrapped)",
        "alpha4": "alpha2 or alpha2 + pi (wrapped), whichever gives the residual its sign",
    }

    # Fig. 4: the gaits
    say("gaits (Fig. 4)")
    specs = [get_gait(g) for g in GAIT_NAMES]
    _save(_gaits_figure(specs, vehicle), out / "fig04_gaits.png")
    files["fig04_gaits.png"] = "Gaits 1-3 in the alpha1-alpha2 plane and their alpha3, alpha4 (paper Fig. 4)"

    # Figs. 5-7: unacceptable attitudes and acceptable fractions
    say("unacceptable attitudes (Figs. 5-7)")
    gaits_summary: dict[str, Any] = {}
    fractions: dict[str, tuple[float, float]] = {}
    for spec in specs:
        for s in (spec, spec.biased(0.8)):
            u = analysis.unacceptable_attitudes(s, vehicle)
            f80 = analysis.acceptable_fraction(s, vehicle, ACCEPT_LIMIT_DEG)
            f89 = analysis.acceptable_fraction(s, vehicle, ACCEPT_WIDE_LIMIT_DEG, n_grid=179)
            fractions[s.name] = (f80, f89)
            pts = u.points()
            inside = int(np.count_nonzero((np.abs(pts[0]) <= math.radians(ACCEPT_LIMIT_DEG))
                                          & (np.abs(pts[1]) <= math.radians(ACCEPT_LIMIT_DEG))))
            gaits_summary[s.name] = {
                "description": s.description, "colour": s.colour, "bias": s.bias,
                "acceptable_fraction_80deg": f80, "acceptable_fraction_89deg": f89,
                "unacceptable_curve_points": int(pts[0].size),
                "unacceptable_curve_points_within_80deg": inside,
                "unacceptable_line_instants": int(np.count_nonzero(np.isfinite(u.line_phi_rad))),
                "no_unacceptable_attitude": u.empty,
            }
    for k, spec in enumerate(specs):
        fname = f"fig{5 + k:02d}_unacceptable_{spec.name}.png"
        _save(_unacceptable_figure(spec, spec.biased(0.8), vehicle, fractions), out / fname)
        files[fname] = f"unacceptable attitudes of {GAIT_TITLES[spec.name]} (red) and its biased version (blue) (paper Fig. {5 + k})"

    # Fig. 8: gait 1 over one period
    say("gait 1 over one period (Fig. 8)")
    g1 = specs[0]
    t = np.linspace(0.0, g1.period_s, 1001)
    alpha, _ = alpha_at(g1, t, vehicle)
    _save(_tilts_figure(t, [alpha[:, i] for i in range(4)], "Gait 1 within the first period"),
          out / "fig08_gait1_period.png")
    files["fig08_gait1_period.png"] = "Gait 1's four tilts over its first period (paper Fig. 8)"

    # Figs. 9-11 and the outcomes
    runs: dict[str, tuple[dict, dict]] = {}
    for name, c in tracking_runs(config).items():
        say(f"tracking run {name}")
        runs[name] = _run(c)
    cols1 = runs["gait1_paper"][0]
    names = {"rotor_speeds": "fig09_rotor_speeds", "trajectory": "fig10_trajectory", "error": "fig11_error",
             "tilts": "gait1_tilts", "decoupling_margin": "gait1_decoupling_margin", "lap_rms": "gait1_lap_rms"}
    written = plot_tracking_figures(cols1, out, "", PAPER_LAP_S, file_names=names, title="Gait 1, paper setting")
    captions = {"fig09_rotor_speeds": "rotor speeds of the Gait 1 run (paper Fig. 9)",
                "fig10_trajectory": "trajectory (red) against the reference (blue) (paper Fig. 10)",
                "fig11_error": "position error per axis and its norm (paper Fig. 11)"}
    for p in written:
        files[p.name] = captions.get(p.stem, f"{p.stem.replace('_', ' ')} of the Gait 1 run")
    _save(_outcomes_figure(runs), out / "fig12_tracking_outcomes.png")
    files["fig12_tracking_outcomes.png"] = "error norm of every tracking run, failures marked with their exit reason"

    summary = {
        "acceptable_fraction_definition": (
            "share of a 1-deg grid of |phi|, |theta| <= limit whose attitudes keep det Delta of one sign with "
            "|det Delta| / |det Delta_hover| > 1e-3 at every one of 200 instants of the gait period"),
        "colour_map": colour_summary,
        "gaits": gaits_summary,
        "tracking_scenario": {"reference": "x = 5 cos(0.1 t), y = 5 sin(0.1 t), z = 0 (ENU)",
                              "duration_s": PAPER_DURATION_US / 1e6, "lap_s": PAPER_LAP_S, "log_rate_hz": 1e6 / LOG_INTERVAL_US,
                              "initial_rotor_speed_rad_s": config.simulation.initial_rotor_speed_rad_s},
        "tracking": {name: s for name, (_, s) in runs.items()},
        "figures": files,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    say(f"wrote {len(files)} figures and summary.json to {out}")
    return summary
