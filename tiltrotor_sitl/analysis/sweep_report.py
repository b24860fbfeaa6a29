"""``tiltrotor-sitl analyze SWEEP_DIR``: the report of a parameter sweep (``tiltrotor-sitl sweep``).

* ``success_<y>_vs_<x>.png``: the success rate (the run COMPLETED: neither lost control, nor
  diverged, nor went singular) over two swept axes, every other axis aggregated;
* ``rms_<y>_vs_<x>.png``: the median whole-run RMS tracking error of the successful cases;
* ``success_by_gait.png`` when ``gait`` is swept, and ``success_by_gait_<y>_vs_<x>.png``: the
  success heat map per gait;
* ``attitudes_closed_loop.png`` when gait, initial roll and initial pitch are swept: the
  closed-loop counterpart of Figs. 5-7, each gait's open-loop unacceptable attitudes beside the
  starting attitudes it recovered from;
* ``tracking_error_by_case.png`` when the sweep kept its state tables (``--keep-tables``:
  Parquet; ``--mcap``: MCAP logs; each read by :func:`analysis.logs.read_log`, Parquet first):
  the tracking error over time of up to :data:`MAX_TRACES` cases, coloured by exit reason;
* ``summary.json``: counts by exit reason, success rate overall, by gait and per heat-map cell,
  and ``tables``: how many cases kept a table in which format, and the largest error each
  plotted table holds.

An axis with at most :data:`MAX_LEVELS` distinct values is shown value by value; a continuous
one (random samples) is cut into :data:`BINS` quantile bins.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CliError

#: the sweep folder's layout (sweep/store.py writes it; one definition)
SWEEP_JSON = "sweep.json"
RESULTS_DIR = "results"
TABLES_DIR = "tables"
#: with ``sweep --mcap``: each case's state table as an MCAP log, ``mcap/<case id>.mcap``
MCAP_DIR = "mcap"
SUCCESS = "COMPLETED"
#: the most kept tables the report reads and draws (a sweep may keep thousands)
MAX_TRACES = 40
MAX_LEVELS = 12
BINS = 8


def is_sweep_dir(path: Path) -> bool:
    return (Path(path) / SWEEP_JSON).is_file()


def read_results(root: Path):
    """The results dataset as one pyarrow table, and the folder's sweep.json."""
    import pyarrow.dataset as ds

    meta = json.loads((Path(root) / SWEEP_JSON).read_text())
    results = Path(root) / RESULTS_DIR
    if not any(results.glob("*.parquet")):
        raise CliError(f"{root}: no results yet (run the sweep first)")
    return ds.dataset(results, format="parquet").to_table(), meta


def _levels(values: list[Any]) -> tuple[np.ndarray, list[str]]:
    """(level index per value, level labels)."""
    shown = [v if isinstance(v, (int, float, str, bool)) or v is None else json.dumps(v) for v in values]
    distinct = sorted(set(shown), key=lambda v: (isinstance(v, str), v))
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in distinct)
    if len(distinct) <= MAX_LEVELS or not numeric:
        index = {v: i for i, v in enumerate(distinct)}
        labels = [f"{v:.3g}" if isinstance(v, float) else str(v) for v in distinct]
        return np.array([index[v] for v in shown]), labels
    x = np.asarray(shown, float)
    edges = np.unique(np.quantile(x, np.linspace(0, 1, BINS + 1)))
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    return idx, [f"{lo:.3g}..{hi:.3g}" for lo, hi in zip(edges[:-1], edges[1:])]


def _cells(table, x: str, y: str) -> dict[str, Any]:
    xi, xl = _levels(table.column(x).to_pylist())
    yi, yl = _levels(table.column(y).to_pylist())
    ok = np.array([r == SUCCESS for r in table.column("exit_reason").to_pylist()])
    rms = np.array([np.nan if v is None else v for v in table.column("rms_error_m").to_pylist()], float)
    rate = np.full((len(yl), len(xl)), np.nan)
    med = np.full((len(yl), len(xl)), np.nan)
    count = np.zeros((len(yl), len(xl)), int)
    for j in range(len(yl)):
        for i in range(len(xl)):
            sel = (xi == i) & (yi == j)
            count[j, i] = int(sel.sum())
            if sel.any():
                rate[j, i] = float(ok[sel].mean())
                good = rms[sel & ok]
                if good.size and np.isfinite(good).any():
                    med[j, i] = float(np.nanmedian(good))
    return {"x": x, "y": y, "x_levels": xl, "y_levels": yl, "cases": count, "success_rate": rate,
            "median_rms_m": med}


def _heat(cells: dict, what: str, title: str, path: Path, cmap: str, vmin=None, vmax=None) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(1.2 + 0.7 * len(cells["x_levels"]), 1.2 + 0.5 * len(cells["y_levels"])), dpi=110)
    _heat_axes(fig, fig.add_subplot(), cells, what, title, cmap, vmin, vmax)
    fig.tight_layout()
    fig.savefig(path)


def _heat_panels(table, x: str, y: str, path: Path) -> None:
    """The success rate over (x, y), one panel per gait: with the initial roll and pitch as x and
    y, which starting attitudes each gait recovers from in closed loop (paper Figs. 5-7 show
    the open-loop unacceptable attitudes of the same gaits)."""
    import pyarrow.compute as pc
    from matplotlib.figure import Figure

    gaits = sorted(set(table.column("gait").to_pylist()))
    fig = Figure(figsize=(0.5 + 3.6 * len(gaits), 3.4), dpi=110)
    for k, g in enumerate(gaits):
        cells = _cells(table.filter(pc.equal(table.column("gait"), g)), x, y)
        _heat_axes(fig, fig.add_subplot(1, len(gaits), k + 1), cells, "success_rate", f"{g}: success rate",
                   "RdYlGn", 0, 1, colorbar=k == len(gaits) - 1)
    fig.tight_layout()
    fig.savefig(path)


ROLL, PITCH = "simulation.initial_roll_rad", "simulation.initial_pitch_rad"


def _attitude_figure(table, path: Path) -> None:
    """Paper Figs. 5-7 in closed loop: per gait, the open-loop unacceptable attitudes (red; the
    gait's singular set over one period, metrics.unacceptable_attitudes, for the default vehicle)
    and, as dots, each initial (roll, pitch) the sweep started from, coloured by the share of its
    cases that COMPLETED (green) or not (red); every other axis aggregated."""
    import math

    import pyarrow.compute as pc
    from matplotlib.figure import Figure

    from ..core.gait import resolve_gait
    from ..core.params import VehicleParams
    from . import metrics

    gaits = sorted(set(table.column("gait").to_pylist()))
    fig = Figure(figsize=(1.2 + 4.0 * len(gaits), 3.6), dpi=110, layout="constrained")
    vehicle = VehicleParams()
    for k, g in enumerate(gaits):
        ax = fig.add_subplot(1, len(gaits), k + 1)
        try:
            u = metrics.unacceptable_attitudes(resolve_gait(g), vehicle, roll_limit_rad=math.pi)
            if np.any(np.isfinite(u.theta_rad)):
                ax.plot(np.degrees(u.phi_rad).T, np.degrees(u.theta_rad).T, color="tab:red", lw=1.2, alpha=0.5)
            for x in np.degrees(u.line_rolls()):
                ax.axvline(x, color="tab:red", lw=1.2, alpha=0.7)
        except Exception:  # a gait the open-loop analysis cannot draw: the dots alone
            pass
        rows = table.filter(pc.equal(table.column("gait"), g))
        roll = np.degrees(np.asarray(rows.column(ROLL).to_pylist(), float))
        pitch = np.degrees(np.asarray(rows.column(PITCH).to_pylist(), float))
        ok = np.array([r == SUCCESS for r in rows.column("exit_reason").to_pylist()], float)
        starts = sorted(set(zip(roll.round(6), pitch.round(6))))
        rate = [ok[(roll.round(6) == a) & (pitch.round(6) == b)].mean() for a, b in starts]
        sc = ax.scatter([a for a, _ in starts], [b for _, b in starts], c=rate, cmap="RdYlGn", vmin=0, vmax=1,
                        s=40, edgecolors="k", linewidths=0.5, zorder=3)
        ax.set_xlim(-180, 180)
        ax.set_ylim(-90, 90)
        ax.set_xlabel("initial roll (deg)")
        ax.set_ylabel("initial pitch (deg)")
        ax.set_title(f"{g}\nclosed-loop success (dots), open-loop unacceptable (red)", fontsize=8)
    fig.colorbar(sc, ax=fig.axes, label="success rate")
    fig.savefig(path)


def _heat_axes(fig, ax, cells: dict, what: str, title: str, cmap: str, vmin=None, vmax=None,
               colorbar: bool = True) -> None:
    data = cells[what]
    im = ax.imshow(data, origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
    for (j, i), v in np.ndenumerate(data):
        if np.isfinite(v):
            ax.text(i, j, f"{v:.2g}", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(cells["x_levels"])), cells["x_levels"], rotation=45, ha="right", fontsize=7)
    ax.set_yticks(range(len(cells["y_levels"])), cells["y_levels"], fontsize=7)
    ax.set_xlabel(cells["x"])
    ax.set_ylabel(cells["y"])
    ax.set_title(title, fontsize=9)
    if colorbar:
        fig.colorbar(im, ax=ax)


def _by_gait(table, path: Path) -> dict[str, float]:
    from matplotlib.figure import Figure

    gaits = table.column("gait").to_pylist()
    ok = [r == SUCCESS for r in table.column("exit_reason").to_pylist()]
    names = sorted(set(gaits))
    rates = {g: float(np.mean([o for gg, o in zip(gaits, ok) if gg == g])) for g in names}
    fig = Figure(figsize=(1.5 + 0.8 * len(names), 3.0), dpi=110)
    ax = fig.add_subplot()
    ax.bar(names, [rates[g] for g in names], color="tab:blue")
    ax.set_ylim(0, 1)
    ax.set_ylabel("success rate")
    ax.set_title("success by gait (all other axes aggregated)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    return rates


def kept_table(root: Path, case_id: str) -> Path | None:
    """A case's kept state table: its Parquet table, else its MCAP log, else None."""
    for path in (Path(root) / TABLES_DIR / f"case_id={case_id}" / "state.parquet", Path(root) / MCAP_DIR /
                 f"{case_id}.mcap"):
        if path.is_file():
            return path
    return None


def _error_traces(root: Path, table, path: Path) -> dict[str, Any] | None:
    """The kept tables' tracking error over time (up to MAX_TRACES cases, by case id)."""
    from matplotlib.figure import Figure

    from .logs import read_log

    ids, reasons = table.column("case_id").to_pylist(), table.column("exit_reason").to_pylist()
    kept = sorted((cid, reason, p) for cid, reason in zip(ids, reasons) if (p := kept_table(root, cid)) is not None)
    if not kept:
        return None
    formats = {"parquet": sum(p.suffix == ".parquet" for _, _, p in kept),
               "mcap": sum(p.suffix == ".mcap" for _, _, p in kept)}
    fig = Figure(figsize=(7.0, 3.6), dpi=110)
    ax = fig.add_subplot()
    colours = {r: f"C{i}" for i, r in enumerate(sorted(set(r for _, r, _ in kept[:MAX_TRACES])))}
    max_error: dict[str, float] = {}
    for cid, reason, p in kept[:MAX_TRACES]:
        cols = read_log(p)
        max_error[cid] = float(np.nanmax(cols["err_m"]))
        ax.plot(cols["t_s"], cols["err_m"], lw=0.8, color=colours[reason], alpha=0.8)
    for reason, colour in colours.items():
        ax.plot([], [], color=colour, label=reason)
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("tracking error |p - p_ref| (m)")
    ax.set_title(f"tracking error of {len(max_error)} of {len(kept)} kept cases", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    return {"kept": len(kept), "formats": formats, "plotted": len(max_error), "max_error_m": max_error}


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def report(root: Path, out: Path, x: str | None = None, y: str | None = None) -> dict[str, Any]:
    table, meta = read_results(root)
    axes = list(meta.get("axes", []))
    for flag, name in (("--x", x), ("--y", y)):
        if name is not None and name not in axes:
            raise CliError(f"{flag} {name!r} is not a swept axis (axes: {', '.join(axes)})")
    plain = [a for a in axes if a != "gait"] or axes
    x = x or (plain[0] if plain else None)
    y = y or next((a for a in plain + axes if a != x), None)
    out.mkdir(parents=True, exist_ok=True)
    reasons = table.column("exit_reason").to_pylist()
    summary: dict[str, Any] = {
        "sweep": str(root), "cases": table.num_rows, "cases_in_spec": meta.get("cases"), "axes": axes,
        "by_exit_reason": {r: reasons.count(r) for r in sorted(set(reasons))},
        "success_rate": reasons.count(SUCCESS) / len(reasons) if reasons else None, "plots": []}
    if "gait" in axes:
        summary["success_by_gait"] = _by_gait(table, out / "success_by_gait.png")
        summary["plots"].append("success_by_gait.png")
    if x and y:
        cells = _cells(table, x, y)
        stem = f"{_safe(y)}_vs_{_safe(x)}"
        _heat(cells, "success_rate", "success rate", out / f"success_{stem}.png", "RdYlGn", 0, 1)
        _heat(cells, "median_rms_m", "median RMS error of the successful cases (m)", out / f"rms_{stem}.png",
              "viridis")
        summary["plots"] += [f"success_{stem}.png", f"rms_{stem}.png"]
        if "gait" in axes and {ROLL, PITCH} <= set(axes):
            _attitude_figure(table, out / "attitudes_closed_loop.png")
            summary["plots"].append("attitudes_closed_loop.png")
        if "gait" in axes and "gait" not in (x, y):
            _heat_panels(table, x, y, out / f"success_by_gait_{stem}.png")
            summary["plots"].append(f"success_by_gait_{stem}.png")
        summary["heatmap"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in cells.items()}
    tables = _error_traces(root, table, out / "tracking_error_by_case.png")
    if tables is not None:
        summary["tables"] = tables
        summary["plots"].append("tracking_error_by_case.png")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True, default=str) + "\n")
    return summary
