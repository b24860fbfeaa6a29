"""``tiltrotor-sitl sweep SPEC.toml``: a parameter sweep on Dask distributed.

The spec (its format: tiltrotor_sitl/sweep/spec.py, README "Sweeps") names the axes; every
case is validated before anything runs (a bad spec: one line, exit 2).  By default the cases
run on an embedded local cluster with one worker process per core; --scheduler runs them on
an existing Dask cluster.  Results go to --out as a Parquet dataset with one row per case;
re-running the same spec into the same folder runs only the cases not yet there.
Report: tiltrotor-sitl analyze SWEEP_DIR --x AXIS --y AXIS.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import signal
from pathlib import Path

from ..errors import CliError
from ..argtypes import plain_text


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _port(text: str) -> int:
    v = _positive_int(text)
    if v > 65535:
        raise argparse.ArgumentTypeError(f"must be a port number (1..65535), got {v}")
    return v


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _mcap_writer():
    """The MCAP table writer of ``simulate --mcap`` (one writer: telemetry.log_mcap), its
    DiskError as the OSError the sweep's store expects of a failed write."""
    from ..telemetry.log_mcap import write_table_mcap
    from ..telemetry.log_writers import DiskError

    def write(path: Path, columns) -> None:
        try:
            write_table_mcap(path, columns, source="sweep")
        except DiskError as exc:
            raise OSError(exc.errno, os.strerror(exc.errno) if exc.errno else str(exc)) from None
    return write


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a parameter sweep (TOML spec) on Dask distributed",
                       description=plain_text(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", type=Path, metavar="SPEC.toml")
    p.add_argument("--out", type=Path, default=None, help="results folder (default runs/sweeps/<spec name>)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                   help="an existing Dask scheduler (default: an embedded local cluster)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="local cluster: worker processes (default: one per core)")
    p.add_argument("--keep-tables", action="store_true",
                   help="also keep each case's state table (Parquet, tables/case_id=<id>/state.parquet)")
    p.add_argument("--mcap", action="store_true",
                   help="also keep each case's state table as an MCAP log (mcap/<id>.mcap: the channels of "
                        "log and view, for Foxglove and PlotJuggler); with --keep-tables as well, both")
    p.add_argument("--dashboard", type=_port, default=None, metavar="PORT",
                   help="local cluster: serve the Dask dashboard on 127.0.0.1:PORT (needs bokeh)")
    p.add_argument("--progress", choices=("auto", "always", "never"), default="auto",
                   help="progress bar (auto: a bar on a terminal, a line every 10 s elsewhere)")
    p.add_argument("--check", action="store_true", help="validate the spec, print the case count and exit")
    p.set_defaults(func=sweep_main)


def sweep_main(args: argparse.Namespace) -> int:
    from ..sweep.cases import resolve
    from ..sweep.spec import read_spec

    if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise CliError(f"--scheduler {args.scheduler!r}: give a Dask address such as tcp://HOST:8786")
    if args.dashboard is not None and args.scheduler is None and importlib.util.find_spec("bokeh") is None:
        raise CliError("--dashboard: the Dask dashboard needs bokeh (pip install 'bokeh>=3.1')")
    spec = read_spec(args.spec)
    cases = resolve(spec)
    print(f"sweep: {args.spec}: {len(cases)} cases over {len(spec.axes)} axes "
          f"({', '.join(a.key for a in spec.axes)})")
    if args.check:
        return 0
    from ..sweep.engine import run_sweep

    out = args.out or Path("runs/sweeps") / args.spec.stem
    # SIGTERM ends the sweep as Ctrl-C does: the cluster is closed, every finished batch is kept
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        outcome = run_sweep(spec, cases, out, scheduler=args.scheduler, n_workers=args.workers,
                            keep_tables=args.keep_tables, mcap_writer=_mcap_writer() if args.mcap else None,
                            dashboard_port=args.dashboard, progress=args.progress)
    except OSError as exc:  # the scheduler address refused the connection, a port in use
        raise CliError(f"{exc}") from None
    except KeyboardInterrupt:
        print(f"sweep: interrupted; the finished batches are in {out}: the same command resumes", flush=True)
        return 130
    print(f"sweep: {outcome.total} cases in {out}: {outcome.ran} run now, {outcome.skipped} skipped (already done), "
          f"{outcome.failed} failed runs, {outcome.errors} errors")
    return 0
