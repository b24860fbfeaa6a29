"""The paper's figures (PNG) and the numbers behind them (``summary.json``): ``tiltrotor-sitl figures``.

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
* ``fig05/06/07_unacceptable_gaitN.png`` (paper Figs. 5-7): the unacceptable attitudes over
  every attitude, roll -180..180 deg and pitch -90..90 deg: the union over one period of the
  sets det Delta = 0 (docs/model.md §5), red for the gait, blue for its biased version (alpha3,
  alpha4 scaled to 0.8).  On the gait surface det Delta = cos phi D_z / m, so the red set is the
  two lines roll = +-90 deg; the biased gaits' blue curves cross the whole window.  The dashed
  square is |phi|, |theta| <= 80 deg; the legend gives the acceptable fraction of that square and
  of all attitudes.
* ``fig08_gait1_period.png``: Gait 1's four tilts over its first period.
* ``fig09_rotor_speeds.png``, ``fig10_trajectory.png``, ``fig11_error.png`` (paper Figs. 9-11):
  the Gait 1 tracking run of the paper's scenario (circle of radius 5 m at 0.1 rad/s, start at
  the origin at rest with |varpi| = 300 rad/s, zero reference acceleration, two laps, logged at
  100 Hz) with the first set of gains (``figures``: the ``paper`` preset): signed rotor speeds,
  and below them the first seconds (the rotors' spin-up and the altitude's dip and recovery);
  the trajectory (red) against the reference circle (blue), top view and altitude; the
  position error per axis (the paper's "dynamic state error") and its norm on a log scale.
  ``*_tuned.png`` are the same figures for the tuned defaults, drawn beside them.
* ``fig12_tracking_outcomes.png`` (and ``_tuned``): left, the error norm of every tracking run
  of ``summary.json`` (Gait 1 with zero reference acceleration and with full feed-forward; Gaits 2
  and 3 with sign-fixed and with reversible motors), a failed run ending in a cross labelled with
  its exit reason; right, the roll of the failed runs over the first FAILURE_ZOOM_S with their
  first rotor saturation (o) and the instant the run ended (x), against roll +-90 deg where
  det Delta = cos phi D_z / m vanishes on the gait surface.
* ``gait1_tilts.png``, ``gait1_decoupling_margin.png``, ``gait1_lap_rms.png`` (and ``_tuned``):
  the remaining plots of figures.plot_tracking_figures for the same run.

Definitions
-----------
* **Colours** [docs/model.md §4]: for a chosen residual sign every (alpha1, alpha2) has two robust
  (alpha3, alpha4); blue is the one with alpha3 = alpha1, red the one with alpha3 = alpha1 + pi.
* **Acceptable fraction** (metrics.acceptable_fraction): the share of a 1-deg grid of an
  attitude window whose attitudes keep det Delta of one sign with |det Delta| / |det Delta_hover|
  > 1e-3 (the controller's singular threshold) at every one of 200 instants of the gait period.
  An attitude where det Delta crosses or touches zero at some instant is unacceptable.  Two
  windows (metrics.WINDOWS): |phi|, |theta| <= 80 deg, and all attitudes (roll +-180 deg, pitch
  +-89 deg: pitch +-90 deg is the Euler angles' own singularity, where det Delta is undefined).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from matplotlib.figure import Figure

from . import metrics
from .figures import _save, _tilts_figure, plot_tracking_figures
from .map_figures import GAIT_TITLES, colour_map_figure, gaits_figure, unacceptable_figure
from ..core.scenario import LAP_S as PAPER_LAP_S, PAPER_OMEGA_RAD_S, PAPER_RADIUS_M

#: two laps of the paper's circle (4 pi / 0.1 s), on the microsecond clock
PAPER_DURATION_US = int(round(2 * PAPER_LAP_S * 1e6)) // 1000 * 1000
LOG_INTERVAL_US = 10_000  # 100 Hz
#: Fig. 9's lower row: the first seconds, where the rotors spin up and the altitude dips and recovers
START_TRANSIENT_S = 5.0
COLOUR_MAP_N = 1000
ACCEPT_LIMIT_DEG = metrics.WINDOW_80.roll_limit_deg
GAIT_NAMES = ("gait1", "gait2", "gait3")


def tracking_runs(config) -> dict[str, Any]:
    """The tracking runs behind summary.json: name -> SimConfig."""
    c = config
    ff = dataclasses.replace(c, controller=dataclasses.replace(c.controller, feedforward_acceleration=True))
    runs = {"gait1": dataclasses.replace(c, gait="gait1"),
            "gait1_feedforward": dataclasses.replace(ff, gait="gait1")}
    for g in ("gait2", "gait3"):
        runs[f"{g}_sign_fixed"] = dataclasses.replace(
            c, gait=g, limits=dataclasses.replace(c.limits, reversible_motors=False))
        runs[f"{g}_reversible"] = dataclasses.replace(
            c, gait=g, limits=dataclasses.replace(c.limits, reversible_motors=True))
    return runs


def _seconds(t_us: int | None) -> float | None:
    return None if t_us is None else t_us / 1e6


def _run(config):
    from ..core import layout
    from ..core.sim import Simulation
    from ..core.events import CircleReference

    sim = Simulation(config, reference=CircleReference(PAPER_RADIUS_M, PAPER_OMEGA_RAD_S))
    result = sim.run(PAPER_DURATION_US, LOG_INTERVAL_US)
    cols = metrics.columns_of(result.table, layout.LOG_COLUMNS)
    s = metrics.tracking_summary(cols, PAPER_LAP_S)
    s.update({"gait": sim.gait.name,
              "feedforward_acceleration": config.controller.feedforward_acceleration,
              "reversible_motors": config.limits.reversible_motors,
              "exit_reason": result.exit_reason.name, "exit_message": result.exit_reason.value,
              "failed": result.exit_reason.failed, "t_end_s": result.t_end_us / 1e6,
              "saturated_steps": result.saturated_steps, "reference_clamped_steps": result.clamped_steps,
              "first_saturation_s": _seconds(result.first_saturation_us),
              "lost_control_s": _seconds(result.lost_control_us), "failure_detail": result.failure_detail,
              "gait_warnings": list(result.gait_check.warnings),
              "gait_predicts_saturation": result.gait_check.predicts_saturation})
    return cols, s


#: Fig. 12's right panel: the start, where the sign-fixed red gaits fail
FAILURE_ZOOM_S = 0.5


def _outcomes_figure(runs: dict[str, tuple[dict, dict]], set_name: str) -> Figure:
    """Left: the error norm of every run (x: the named failure).  Right: the roll of the runs that
    failed, over the first FAILURE_ZOOM_S, with the instant of the first saturation (o) and of the
    failure (x): on the gait surface det Delta = cos(phi) D_z / m, so roll +-90 deg is singular."""
    fig = Figure(figsize=(14, 5.8), layout="constrained")
    ax, ar = fig.subplots(1, 2, width_ratios=(1.45, 1))
    colours = {"gait1": "tab:blue", "gait1_feedforward": "tab:cyan", "gait2_sign_fixed": "tab:red",
               "gait2_reversible": "tab:orange", "gait3_sign_fixed": "darkred", "gait3_reversible": "tab:pink"}
    failed = []
    for name, (cols, s) in runs.items():
        t, e = cols["t_s"], np.maximum(metrics._error_column(cols), 1e-6)
        rms = s["last_lap_rms_m"]
        tail = f"last-lap RMS {100 * rms:.3g} cm" if rms is not None else f"{s['exit_reason']} at {s['t_end_s']:.3f} s"
        ls = "--" if "reversible" in name or "feedforward" in name else "-"
        ax.semilogy(t, e, color=colours.get(name), lw=1.3, ls=ls, label=f"{name}: {tail}")
        if s["failed"]:
            ax.semilogy(t[-1:], e[-1:], "x", color=colours.get(name), ms=12, mew=2.5)
            failed.append((name, cols, s))
    ax.set_xscale("symlog", linthresh=10.0)
    ticks = [0, 2, 4, 6, 8, 10, 20, 50, 100]
    ax.set_xticks(ticks, labels=[str(x) for x in ticks])
    ax.set_xlabel("time [s] (linear to 10 s, then log)")
    ax.set_ylabel("|position error| [m] (log)")
    ax.set_title(f"Tracking outcomes on the paper's circle, {set_name}", fontsize=11)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper right", fontsize=9)

    for y in (-90.0, 90.0):
        ar.axhline(y, color="0.4", lw=3.0, alpha=0.35)
    ar.plot([], [], color="0.4", lw=3.0, alpha=0.35, label="roll ±90°: det Δ = 0 on the gait surface")
    for name, cols, s in failed:
        c = colours.get(name)
        t, roll = cols["t_s"], np.degrees(cols["roll_rad"])
        early = t <= FAILURE_ZOOM_S
        ar.plot(t[early], roll[early], color=c, lw=1.5, marker=".", ms=4)
        first = s.get("first_saturation_s")
        if first is not None and first <= FAILURE_ZOOM_S:
            k = int(np.argmin(np.abs(t - first)))
            ar.plot(t[k], roll[k], "o", color=c, ms=9, mfc="none", mew=2)
        if t[-1] <= FAILURE_ZOOM_S:
            ar.plot(t[-1], roll[-1], "x", color=c, ms=12, mew=2.5)
        sat = f"first saturation {first:.3f} s, " if first is not None else "no saturation, "
        ar.plot([], [], color=c, lw=1.5, label=f"{name}: {sat}{s['exit_reason']} {s['t_end_s']:.3f} s")
    if failed:
        ar.plot([], [], "o", color="k", mfc="none", mew=2, ms=9, label="first rotor saturation")
        ar.plot([], [], "x", color="k", mew=2.5, ms=12, label="the run ends: the named exit reason")
    else:
        ar.text(0.5, 0.5, "no run failed", ha="center", va="center", transform=ar.transAxes)
    ar.set_xlim(-0.02 * FAILURE_ZOOM_S, FAILURE_ZOOM_S)  # room for a marker at t = 0
    ar.set_ylim(-120, 120)
    ar.set_yticks(np.arange(-90, 91, 30))
    ar.set_xlabel("time [s]")
    ar.set_ylabel("roll $\\phi$ [deg]")
    ar.set_title(f"The failed runs' roll over the first {FAILURE_ZOOM_S:g} s", fontsize=11)
    ar.grid(True, alpha=0.3)
    # the failed rolls climb toward +90 deg: between the roll -90 deg line and 0 the right side is empty
    ar.legend(loc="lower right", bbox_to_anchor=(1.0, 0.15), fontsize=8)
    return fig


def _set_summary(c) -> dict[str, Any]:
    """What differs between the tracking sets, as summary.json reports it."""
    g = c.controller
    return {"kp_attitude_1_s2": list(g.kp_attitude_1_s2), "kd_attitude_1_s": list(g.kd_attitude_1_s),
            "kp_z_1_s2": g.kp_z_1_s2, "kd_z_1_s": g.kd_z_1_s, "kp_xy_1_s2": g.kp_xy_1_s2, "kd_xy_1_s": g.kd_xy_1_s,
            "rotor_time_constant_s": c.plant.rotor_time_constant_s,
            "initial_rotor_speed_rad_s": c.simulation.initial_rotor_speed_rad_s}


def default_sets() -> dict[str, Any]:
    """The configurations ``figures`` draws by default: the ``paper`` preset, then the tuned
    defaults beside it."""
    from ..core.presets import PAPER, TUNED, load_preset

    return {PAPER: load_preset(PAPER).config, TUNED: load_preset(TUNED).config}


def make_figures(out_dir, sets: Mapping[str, Any] | None = None, *, titles: Mapping[str, str] | None = None,
                 progress: Callable[[str], None] | None = None) -> dict:
    """Regenerate the paper's figures as PNG in ``out_dir`` and write ``summary.json``
    (the numbers behind each figure).  Returns the summary.  See the module docstring for
    what each figure shows.

    ``sets`` maps a name to a SimConfig (default :func:`default_sets`).  The first set draws
    every figure (its vehicle also Figs. 2-8); each further set draws Figs. 9-12 again, beside
    them, as ``<stem>_<name>.png``.  ``titles`` names a set in the figures (default: "<name> preset")."""
    from ..core.gait import alpha_at, get_gait

    sets = dict(sets or default_sets())
    if not sets:
        raise ValueError("make_figures needs at least one configuration")
    config = next(iter(sets.values()))
    vehicle = config.vehicle
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda text: None)
    files: dict[str, str] = {}

    # Figs. 2-3: the colour maps
    say("colour maps (Figs. 2-3)")
    cm = metrics.colour_map_grid(vehicle, COLOUR_MAP_N)
    for sign, fname in ((1, "fig02_colour_map_positive.png"), (-1, "fig03_colour_map_negative.png")):
        _save(colour_map_figure(cm, sign), out / fname)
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
    _save(gaits_figure(specs, vehicle), out / "fig04_gaits.png")
    files["fig04_gaits.png"] = "Gaits 1-3 in the alpha1-alpha2 plane and their alpha3, alpha4 (paper Fig. 4)"

    # Figs. 5-7: unacceptable attitudes and acceptable fractions
    say("unacceptable attitudes (Figs. 5-7)")
    gaits_summary: dict[str, Any] = {}
    fractions: dict[str, dict[str, float]] = {}
    for spec in specs:
        for s in (spec, spec.biased(0.8)):
            u = metrics.unacceptable_attitudes(s, vehicle)
            fractions[s.name] = {w.name: metrics.acceptable_fraction(s, vehicle, window=w) for w in metrics.WINDOWS}
            pts = u.points()
            inside = int(np.count_nonzero((np.abs(pts[0]) <= math.radians(ACCEPT_LIMIT_DEG))
                                          & (np.abs(pts[1]) <= math.radians(ACCEPT_LIMIT_DEG))))
            rolls = u.line_rolls()
            gaits_summary[s.name] = {
                "description": s.description, "colour": s.colour, "bias": s.bias,
                **{f"acceptable_fraction_{w}": f for w, f in fractions[s.name].items()},
                "unacceptable_curve_points": int(pts[0].size),
                "unacceptable_curve_points_within_80deg": inside,
                "unacceptable_line_instants": int(np.count_nonzero(np.isfinite(u.line_phi_rad).any(axis=1))),
                "unacceptable_line_rolls_deg": [float(x) for x in np.degrees(rolls)] if rolls.size <= 8 else None,
                "no_unacceptable_attitude_within_80deg": inside == 0 and not np.any(
                    np.abs(rolls) <= math.radians(ACCEPT_LIMIT_DEG)),
                "no_unacceptable_attitude": u.empty,
            }
    for k, spec in enumerate(specs):
        fname = f"fig{5 + k:02d}_unacceptable_{spec.name}.png"
        _save(unacceptable_figure(spec, spec.biased(0.8), vehicle, fractions), out / fname)
        files[fname] = (f"unacceptable attitudes of {GAIT_TITLES[spec.name]} (red) and its biased version (blue) "
                        f"over roll ±180°, pitch ±90° (paper Fig. {5 + k})")

    # Fig. 8: gait 1 over one period
    say("gait 1 over one period (Fig. 8)")
    g1 = specs[0]
    t = np.linspace(0.0, g1.period_s, 1001)
    alpha, _ = alpha_at(g1, t, vehicle)
    _save(_tilts_figure(t, [alpha[:, i] for i in range(4)], "Gait 1 within the first period"),
          out / "fig08_gait1_period.png")
    files["fig08_gait1_period.png"] = "Gait 1's four tilts over its first period (paper Fig. 8)"

    # Figs. 9-12 for each set: the first unsuffixed, the others beside them
    tracking: dict[str, dict] = {}
    scenario: dict[str, dict] = {}
    for k, (set_name, c) in enumerate(sets.items()):
        suffix = "" if k == 0 else f"_{set_name}"
        title = (titles or {}).get(set_name, f"{set_name} preset")
        runs: dict[str, tuple[dict, dict]] = {}
        for name, rc in tracking_runs(c).items():
            say(f"tracking run {set_name}: {name}")
            runs[name] = _run(rc)
        stems = {"rotor_speeds": "fig09_rotor_speeds", "trajectory": "fig10_trajectory", "error": "fig11_error",
                 "tilts": "gait1_tilts", "decoupling_margin": "gait1_decoupling_margin", "lap_rms": "gait1_lap_rms"}
        stems = {key: stem + suffix for key, stem in stems.items()}
        written = plot_tracking_figures(runs["gait1"][0], out, "", PAPER_LAP_S, file_names=stems,
                                        title=f"Gait 1, {title}", start_s=START_TRANSIENT_S)
        captions = {"fig09": f"rotor speeds of the Gait 1 run, {title} (paper Fig. 9); below, the first "
                             f"seconds: the rotors' spin-up and the altitude's dip and recovery",
                    "fig10": f"trajectory (red) against the reference (blue), {title} (paper Fig. 10)",
                    "fig11": f"position error per axis and its norm, {title} (paper Fig. 11)"}
        for p in written:
            files[p.name] = captions.get(p.stem[:5], f"{p.stem.replace('_', ' ')} of the Gait 1 run")
        fname = f"fig12_tracking_outcomes{suffix}.png"
        _save(_outcomes_figure(runs, title), out / fname)
        files[fname] = f"error norm of every tracking run, {title}; failures marked with their exit reason"
        tracking[set_name] = {name: s for name, (_, s) in runs.items()}
        scenario[set_name] = {"title": title, **_set_summary(c)}

    summary = {
        "acceptable_fraction_definition": (
            "share of a 1-deg grid of an attitude window whose attitudes keep det Delta of one sign with "
            "|det Delta| / |det Delta_hover| > 1e-3 at every one of 200 instants of the gait period"),
        "acceptable_fraction_windows": {w.name: {"roll_limit_deg": w.roll_limit_deg, "pitch_limit_deg": w.pitch_limit_deg,
                                                 "grid": [w.n_roll, w.n_pitch]} for w in metrics.WINDOWS},
        "colour_map": colour_summary,
        "gaits": gaits_summary,
        "tracking_scenario": {"reference": "x = 5 cos(0.1 t), y = 5 sin(0.1 t), z = 0 (ENU)",
                              "duration_s": PAPER_DURATION_US / 1e6, "lap_s": PAPER_LAP_S,
                              "log_rate_hz": 1e6 / LOG_INTERVAL_US, "sets": scenario},
        "tracking": tracking,
        "figures": files,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    say(f"wrote {len(files)} figures and summary.json to {out}")
    return summary
