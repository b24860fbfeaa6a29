"""``tiltrotor-sitl analyze LOG``: the command line of :mod:`tiltrotor_sitl.analysis.logs`
(its module docstring is the command's ``--help``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..analysis import logs, sweep_report
from ..analysis.logs import analyze
from ..argtypes import plain_text, positive_float


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("analyze", help="plots and summary.json of a logged flight (or a simulate table)",
                       description=plain_text(logs.__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path, metavar="LOG",
                   help="a .parquet or .csv log, a Parquet part directory, a run folder (state.parquet/state.csv), "
                        "or a sweep folder (tiltrotor-sitl sweep --out)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: <LOG without suffix>-analysis)")
    p.add_argument("--lap-s", type=positive_float, default=None, metavar="S",
                   help="lap length in seconds (default: inferred from a circular reference)")
    p.add_argument("--window", default="auto", metavar="auto|all|T0:T1",
                   help="which rows to analyse (default auto: the longest OFFBOARD stretch)")
    p.add_argument("--prefix", default="", help="prefix of the output file names")
    p.add_argument("--x", default=None, metavar="AXIS", help="sweep folder: the heat maps' x axis (a swept key)")
    p.add_argument("--y", default=None, metavar="AXIS", help="sweep folder: the heat maps' y axis")
    p.set_defaults(func=analyze_main)


def _cm(v: float | None) -> str:
    return "-" if v is None else f"{v * 100:.2f} cm"


def analyze_main(args: argparse.Namespace) -> int:
    if sweep_report.is_sweep_dir(args.log):
        return sweep_main(args)
    out = args.out or args.log.with_name(args.log.stem + "-analysis")
    s = analyze(args.log, out, lap_s=args.lap_s, window=args.window, prefix=args.prefix)
    tr, w = s["tracking"], s["window"]
    for note in s["read_notes"]:
        print(f"analyze: note: {s['table']}: {note}")
    print(f"analyze: {args.log}: {w['rows']} of {s['rows_in_log']} rows ({w['kind']}, "
          f"{w['t_start_logged_s']:.2f}..{w['t_end_logged_s']:.2f} s as logged)")
    if s["lap_s"]:
        laps = ", ".join(_cm(v) for v in tr["lap_rms_m"]) or "no complete lap"
        print(f"analyze: lap {s['lap_s']:.2f} s ({s['lap_source']}); RMS per lap: {laps}; "
              f"last lap {_cm(tr['last_lap_rms_m'])}")
    else:
        print(f"analyze: no lap metrics: {s['lap_source']}")
    print(f"analyze: max error {_cm(tr['max_error_m'])}, min decoupling margin "
          f"{'-' if tr['min_det_ratio'] is None else format(tr['min_det_ratio'], '.3g')}")
    meta = s["log_meta"]
    if meta:
        print(f"analyze: log received {meta.get('samples_received')} samples, "
              f"{meta.get('missing_by_sequence')} missing by sequence ({meta.get('status')})")
    for name, why in s["skipped_plots"].items():
        print(f"analyze: skipped plot {name}: {why}")
    print(f"analyze: wrote {len(s['plots'])} plots and summary.json to {out}")
    return 0


def sweep_main(args: argparse.Namespace) -> int:
    out = args.out or args.log / "report"
    s = sweep_report.report(args.log, out, x=args.x, y=args.y)
    rate = "-" if s["success_rate"] is None else f"{s['success_rate']:.1%}"
    reasons = ", ".join(f"{k} {v}" for k, v in s["by_exit_reason"].items())
    print(f"analyze: sweep {args.log}: {s['cases']} cases, success {rate} ({reasons})")
    for gait, r in s.get("success_by_gait", {}).items():
        print(f"analyze:   {gait}: success {r:.1%}")
    print(f"analyze: wrote {len(s['plots'])} plots and summary.json to {out}")
    return 0
