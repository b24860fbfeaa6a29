"""``simulate``, ``figures`` and ``warmup``: the headless core on the command line.

``simulate`` runs the paper's scenario by default (docs/model.md §6): Gait 1, the circle
of eqs. (5)-(7), start at the origin at rest with |varpi| = 300 rad/s, no ground,
zero reference acceleration, for two laps (4 pi / 0.1 s).  It writes the state table
(state.csv and state.parquet, from one Arrow table; the CSV's numbers read back to the same
float64) with one row per logged step and ends with a one-screen summary.  A long table's CSV
is written by polars, at a third of pyarrow's CPU per row; it writes integral values as 1.0
where pyarrow writes 1 (telemetry/state_table.py).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..argtypes import plain_text, positive_float as _positive_float
from ..errors import CliError, GaitError
from ..core.gait import resolve_gait
from ..core.params import SimConfig
from .config_file import load_cli_config
from ..core.presets import PAPER, describe, load_preset, preset_names

from ..core.scenario import DEFAULT_DURATION_S, LAP_S, ReferenceKind, reference_of
#: the state table is held in memory (N_LOG float64 per row): 10 million rows is 3.2 GB, a
#: day at the default 100 Hz.  A longer table is refused up front (exit 2), not run out of memory.
MAX_TABLE_ROWS = 10_000_000


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run the headless simulation (default: the paper's tracking scenario)",
                       description=plain_text(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gait", default=None, help="built-in gait name (default: the config's, gait1)")
    p.add_argument("--duration", type=_positive_float, default=DEFAULT_DURATION_S,
                   help=f"simulated seconds (default: two laps, {DEFAULT_DURATION_S:.2f})")
    p.add_argument("--reference", choices=tuple(k.value for k in ReferenceKind), default="circle",
                   help="circle: paper eqs. 5-7; hover: hold the origin; line: +x at 0.5 m/s from the origin")
    p.add_argument("--feedforward", action="store_true",
                   help="feed the reference acceleration forward (the paper feeds zero)")
    p.add_argument("--reversible-motors", action="store_true",
                   help="let each rotor reverse its spin (beyond the paper)")
    _add_config_arguments(p, default_preset=None)
    p.add_argument("--list-presets", action="store_true", help="list the shipped presets and exit")
    p.add_argument("--out", type=Path, default=Path("runs/simulate"), help="output folder (default runs/simulate)")
    p.add_argument("--log-rate", type=_positive_float, default=100.0, metavar="HZ",
                   help="state-table rows per simulated second (default 100)")
    p.add_argument("--no-parquet", action="store_true", help="write the CSV table only")
    p.add_argument("--no-csv", action="store_true",
                   help="write the Parquet table only (for long runs: the CSV is most of their writing time)")
    p.add_argument("--mcap", action="store_true",
                   help="also write state.mcap: the live view's channels (3-D scene, state) for Foxglove/PlotJuggler")
    p.add_argument("--progress", choices=("auto", "always", "never"), default="auto",
                   help="progress bar (auto: only on a terminal)")
    p.set_defaults(func=simulate_main, exit_fast=True)  # os._exit once done: cli/main.py

    f = sub.add_parser("figures", help="regenerate the paper's figures (PNG) and summary.json")
    f.add_argument("--out", type=Path, default=Path("runs/figures"), help="output folder (default runs/figures)")
    _add_config_arguments(f, default_preset=PAPER)
    f.set_defaults(func=figures_main)

    w = sub.add_parser("warmup", help="compile and cache the numba kernels (run once after installing)")
    w.set_defaults(func=warmup_main)


def _add_config_arguments(p: argparse.ArgumentParser, default_preset: str | None) -> None:
    """--preset and --config; the precedence is presets.py's (defaults < preset < config < flags)."""
    p.add_argument("--preset", default=default_preset, metavar="NAME",
                   help="a shipped configuration (see simulate --list-presets; default "
                        + (f"{default_preset}" if default_preset else "none: the package defaults, = tuned") + ")")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML file overriding the parameters (read on top of --preset)")


def _load_config(path: Path | None, preset: str | None = None) -> SimConfig:
    return load_cli_config(path, preset).sim


def list_presets() -> int:
    for name in preset_names():
        print("\n".join(describe(load_preset(name))))
    return 0


def _prepare_out(path: Path) -> Path:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise CliError(f"output folder {str(path)!r} is not writable: {exc.strerror or exc}") from None
    return path


def build_run(args: argparse.Namespace):
    """(config, reference, lap_s) for a simulate invocation."""
    config = _load_config(args.config, args.preset)
    if args.gait is not None:
        config = dataclasses.replace(config, gait=args.gait)
    if args.feedforward:
        config = dataclasses.replace(config, controller=dataclasses.replace(
            config.controller, feedforward_acceleration=True))
    if args.reversible_motors:
        config = dataclasses.replace(config, limits=dataclasses.replace(config.limits, reversible_motors=True))
    return config, reference_of(ReferenceKind(args.reference)), LAP_S


def simulate_main(args: argparse.Namespace) -> int:
    from ..core import layout
    from ..analysis.tracking import tracking_summary
    from ..core.sim import Simulation
    from ..telemetry import state_table

    if args.list_presets:
        return list_presets()
    config, reference, lap_s = build_run(args)
    dt_us = config.simulation.dt_us
    interval_us = 1e6 / args.log_rate
    if abs(interval_us - round(interval_us)) > 1e-6 or round(interval_us) % dt_us:
        raise CliError(f"--log-rate {args.log_rate:g} Hz must divide the physics rate "
                       f"{config.simulation.physics_rate_hz:g} Hz (a whole number of {dt_us} us steps)")
    interval_us = int(round(interval_us))
    rows = args.duration * 1e6 / interval_us
    if rows > MAX_TABLE_ROWS:
        raise CliError(f"--duration {args.duration:g} s at --log-rate {args.log_rate:g} Hz is {rows:.3g} table rows, "
                       f"beyond the {MAX_TABLE_ROWS:,} the table holds in memory: lower one of them")
    out = _prepare_out(args.out)
    try:
        resolve_gait(config.gait)
        with _numba_without_scipy_blas():  # the first kernel call initialises numba
            sim = Simulation(config, reference=reference)
    except GaitError as exc:
        raise CliError(str(exc)) from None
    for w in sim.gait_check.warnings:
        print(f"warning: gait {sim.gait.name}: {w}", file=sys.stderr)

    until_us = int(round(args.duration * 1e6))
    until_us -= until_us % dt_us
    show = args.progress == "always" or (args.progress == "auto" and sys.stderr.isatty())
    bar = None
    if show:
        from tqdm import tqdm
        bar = tqdm(total=until_us / 1e6, unit="sim s", file=sys.stderr, leave=False,
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")

    def progress(t_us: int) -> None:
        bar.n = t_us / 1e6
        bar.refresh()

    wall0 = time.perf_counter()
    result = sim.run(until_us, interval_us, progress if bar else None)
    wall = time.perf_counter() - wall0
    if bar:
        bar.close()

    table = result.table
    cols = state_table.contiguous_columns(table)
    columns = dict(zip(layout.LOG_COLUMNS, cols))
    arrow = state_table.arrow_table(cols, layout.LOG_COLUMNS)
    written = []
    if not args.no_csv:
        state_table.write_csv(arrow, out / "state.csv")
        written.append(out / "state.csv")
    if not args.no_parquet:
        state_table.write_parquet(arrow, out / "state.parquet")
        written.append(out / "state.parquet")
    if args.mcap:
        from ..telemetry.log_mcap import write_table_mcap
        mcap_path = out / "state.mcap"
        mcap_path.unlink(missing_ok=True)  # simulate rewrites its outputs, as it does state.csv
        write_table_mcap(mcap_path, columns, source="simulate")
        written.append(mcap_path)

    summary = tracking_summary(columns, lap_s)
    summary.update({
        "preset": args.preset,
        "gait": sim.gait.name,
        "reference": args.reference,
        "feedforward_acceleration": config.controller.feedforward_acceleration,
        "reversible_motors": config.limits.reversible_motors,
        "exit_reason": result.exit_reason.name,
        "exit_message": result.exit_reason.value,
        "t_end_s": result.t_end_us / 1e6,
        "saturated_steps": result.saturated_steps,
        "first_saturation_s": None if result.first_saturation_us is None else result.first_saturation_us / 1e6,
        "lost_control_s": None if result.lost_control_us is None else result.lost_control_us / 1e6,
        "failure_detail": result.failure_detail,
        "reference_clamped_steps": result.clamped_steps,
        "rows": int(table.shape[0]),
        "gait_warnings": list(sim.gait_check.warnings),
        "wall_s": wall,
        "real_time_factor": (result.t_end_us / 1e6) / wall if wall > 0 else None,
    })
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    written.append(out / "summary.json")
    _print_summary(summary, written)
    return 0 if not result.exit_reason.failed else 1


#: numba's first use imports this to offer BLAS to np.dot & co. (numba/np/arraymath.py)
_SCIPY_BLAS = "scipy.linalg.cython_blas"


@contextlib.contextmanager
def _numba_without_scipy_blas():
    """Hide scipy's BLAS from numba's one-time initialisation, and only from it.

    When numba first loads or compiles a function it imports ``numba.np.arraymath``, which
    imports ``scipy.linalg.cython_blas`` to see whether BLAS is there; that pulls in all of
    ``scipy.linalg`` (about 0.17 s, a third of numba's start-up; issue 14).  The kernel calls
    no BLAS or LAPACK (it solves its 4x4 system itself, ``kernel.solve4``), and numba keeps
    what it learns only for ``np.correlate``/``np.convolve`` (a plain loop instead of a BLAS
    dot); ``np.dot`` and ``np.linalg`` ask scipy again when they are compiled, after the block
    is lifted.  ``sys.modules[name] = None`` is Python's documented way to make an import
    fail (ModuleNotFoundError); the previous entry is put back.  The table is bit-identical
    either way (tests/integration/test_cli_startup.py)."""
    saved = sys.modules.get(_SCIPY_BLAS, _SCIPY_BLAS)
    if saved is _SCIPY_BLAS:  # not imported yet: hide it
        sys.modules[_SCIPY_BLAS] = None
    try:
        yield
    finally:
        if saved is _SCIPY_BLAS and sys.modules.get(_SCIPY_BLAS, _SCIPY_BLAS) is None:
            del sys.modules[_SCIPY_BLAS]


def _fmt(value, unit: str = "", scale: float = 1.0, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value * scale:.{digits}g}{unit}"


def _print_summary(s: dict, written: list[Path]) -> None:
    lines = [
        f"preset {s['preset'] or 'none (package defaults)'}, gait {s['gait']}, reference {s['reference']}, "
        f"feed-forward {'full' if s['feedforward_acceleration'] else 'velocity only (paper)'}, "
        f"motors {'reversible' if s['reversible_motors'] else 'sign-fixed'}",
        f"exit reason      : {s['exit_reason']} ({s['exit_message']}) at t = {s['t_end_s']:.3f} s",
        f"final error      : {_fmt(s.get('final_error_m'), ' m')}",
        f"last-lap RMS     : {_fmt(s.get('last_lap_rms_m'), ' m')}"
        + (f" (lap {s['laps_complete']} of {s['lap_s']:.2f} s)" if s.get("laps_complete")
           else " (no complete lap: the run is shorter than one lap)"),
        f"saturated steps  : {s['saturated_steps']}"
        + (f" (first at t = {s['first_saturation_s']:.3f} s)" if s.get("first_saturation_s") is not None else ""),
        *([f"failure          : {s['failure_detail']}"] if s.get("failure_detail") else []),
        f"speed            : {_fmt(s['real_time_factor'], 'x real time', digits=4)} ({s['wall_s']:.2f} s wall)",
        "wrote            : " + ", ".join(str(p) for p in written),
    ]
    print("\n".join(lines))


def figures_main(args: argparse.Namespace) -> int:
    """The paper's figures from ``--preset`` (default paper) with ``--config`` on top, and beside
    them (files ``*_tuned.png``) the tuned defaults with the same ``--config``."""
    from ..analysis.paper_figures import make_figures
    from ..core.presets import TUNED

    over = f" + {args.config.name}" if args.config is not None else ""
    sets = {args.preset: _load_config(args.config, args.preset)}
    if args.preset != TUNED:
        sets[TUNED] = _load_config(args.config, TUNED)
    titles = {name: f"{name} preset{over}" for name in sets}
    out = _prepare_out(args.out)
    summary = make_figures(out, sets, titles=titles, progress=lambda text: print(text, file=sys.stderr))
    print(f"wrote figures and summary.json to {out} ({len(list(out.glob('*.png')))} PNG files)")
    return 0 if summary is not None else 1


def warmup_main(args: argparse.Namespace) -> int:
    """Load the kernel of this process's backend, and compile every entry point of the numba kernel
    (the fallback, TILTROTOR_KERNEL=numba: core/backend.py) once; numba caches them next to
    kernel.py (or in $NUMBA_CACHE_DIR), so later runs start in well under a second either way."""
    from ..core import backend
    from ..core.sim import Simulation

    def fly() -> None:
        sim = Simulation()
        sim.run(100_000, 10_000)
        sim.advance(10)

    chosen = backend.BACKEND
    t0 = time.perf_counter()
    try:
        backend.select(backend.Backend.NUMBA)
        fly()
    finally:
        backend.select(chosen)
    t1 = time.perf_counter()
    fly()
    print(f"numba kernels ready ({t1 - t0:.1f} s; cache: {os.environ.get('NUMBA_CACHE_DIR', 'next to the package')}); "
          f"this process runs the {chosen.value} kernel ({time.perf_counter() - t1:.2f} s)")
    return 0
