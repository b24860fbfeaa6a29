"""The paper's drawings of the gait and attitude analysis: the Two Color Map (Figs. 2-3), the gaits
(Fig. 4) and the unacceptable attitudes (Figs. 5-7).  Each function returns a Figure built from
metrics.py's numbers; paper_figures.make_figures saves them (its docstring says what each shows).
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from matplotlib.figure import Figure

from . import metrics

GAIT_TITLES = {"gait1": "Gait 1", "gait2": "Gait 2", "gait3": "Gait 3"}
PLOT_COLOUR = {"blue": "tab:blue", "red": "tab:red"}


def colour_map_figure(cm: metrics.ColourMapGrid, sign: int) -> Figure:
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
        for colour in metrics.COLOURS:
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
        # the axis seen end-on is short on screen: three ticks (-pi, 0, pi) keep it readable
        short = ax.yaxis if which == "3" else ax.xaxis
        short.set_ticks([-math.pi, 0.0, math.pi], labels=["$-\\pi$", "0", "$\\pi$"])
        ax.legend(loc="upper left", markerscale=3)
    ext = [cm.alpha1_rad[0], cm.alpha1_rad[-1], cm.alpha2_rad[0], cm.alpha2_rad[-1]]
    for j, colour in enumerate(metrics.COLOURS):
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


def gaits_figure(specs, vehicle) -> Figure:
    from ..core.gait import alpha_at

    # a square view around every path, with room for the residual-sign curve nearby
    paths = [alpha_at(spec, np.linspace(0.0, spec.period_s, 801), vehicle)[0] for spec in specs]
    lim = max(0.3, max(float(np.abs(a[:, :2]).max()) for a in paths) + 0.15)
    cx, cy = metrics.residual_sign_curve(vehicle, lim_rad=lim + 0.2)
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


def unacceptable_figure(spec, biased, vehicle, fractions: Mapping[str, Mapping[str, float]]) -> Figure:
    """Paper Figs. 5-7: the unacceptable attitudes of ``spec`` (red) and of ``biased`` (blue) over
    the full window (roll +-180 deg, pitch +-90 deg), with the ±80 deg square dashed.
    ``fractions[name][window name]`` is the acceptable fraction shown in the legend.

    Each instant's curve is one Line2D (NaN breaks it); each line phi = const is an axvline in
    the set's colour, so the figure's artists carry the data (tests read them)."""
    fig = Figure(figsize=(11, 7.2), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    full, inner = metrics.WINDOW_FULL, metrics.WINDOW_80
    # blue below, red on top: on the gait surface the red set is the two lines phi = +-90 deg
    for s, colour, width in ((biased, PLOT_COLOUR["blue"], 0.6), (spec, PLOT_COLOUR["red"], 2.2)):
        u = metrics.unacceptable_attitudes(s, vehicle, roll_limit_rad=math.radians(full.roll_limit_deg))
        f = fractions[s.name]
        label = (f"{_gait_title(s.name)}: acceptable {100 * f[inner.name]:.1f} % of the ±80° square, "
                 f"{100 * f[full.name]:.1f} % of all attitudes")
        if np.any(np.isfinite(u.theta_rad)):
            # one polyline per instant; NaN breaks it
            ax.plot(np.degrees(u.phi_rad).T, np.degrees(u.theta_rad).T, color=colour, lw=width, alpha=0.6)
        for x in np.degrees(u.line_rolls()):
            ax.axvline(x, color=colour, lw=width, alpha=0.8)
        ax.plot([], [], color=colour, lw=2.5, label=label)
    lim = inner.roll_limit_deg
    ax.plot([-lim, lim, lim, -lim, -lim], [-lim, -lim, lim, lim, -lim], color="k", ls="--", lw=1.0,
            label=f"|$\\phi$|, |$\\theta$| ≤ {lim:g}°")
    for y in (-90, 90):
        ax.axhline(y, color="0.4", lw=3.0, alpha=0.35)
    ax.plot([], [], color="0.4", lw=3.0, alpha=0.35, label="θ = ±90°: the Euler angles' own singularity")
    ax.set_xlim(-full.roll_limit_deg, full.roll_limit_deg)
    ax.set_ylim(-90, 90)
    ax.set_aspect("equal")
    ax.set_xticks(np.arange(-180, 181, 30))
    ax.set_yticks(np.arange(-90, 91, 30))
    ax.set_xlabel("roll $\\phi$ [deg]")
    ax.set_ylabel("pitch $\\theta$ [deg]")
    ax.set_title(f"Unacceptable attitudes (det Δ = 0 at some instant of the period): {_gait_title(spec.name)} red, "
                 f"biased {_gait_title(spec.name)} blue.\nOn the gait surface det Δ = cos φ · D_z / m: "
                 "singular only at roll ±90° (upside-down flight beyond)", fontsize=10.5)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=9)
    return fig


def _gait_title(name: str) -> str:
    if name in GAIT_TITLES:
        return GAIT_TITLES[name]
    return "biased " + GAIT_TITLES.get(name.replace("-biased", ""), name)
