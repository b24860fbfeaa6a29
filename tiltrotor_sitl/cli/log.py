"""``tiltrotor-sitl log``: record a vehicle's telemetry into a columnar log (Parquet or CSV).

Sources:

* Zenoh (default): subscribes to ``<prefix>/<sysid>/state`` and ``.../status``, connecting to
  ``tcp/127.0.0.1:7447`` (the first service's embedded peer) unless ``--zenoh-connect`` or
  ``--zenoh-config`` says otherwise;
* ``--mavlink URL``: a live MAVLink link (pymavlink URL, e.g. ``udpin:127.0.0.1:14550``);
* ``--tlog FILE``: a MAVLink telemetry log written by the service or MAVProxy.

The columns are those of the core's state table (``layout.LOG_COLUMNS``: t_s, x_m ...,
ref_x_m ..., err_m, rotor1_rad_s ..., tilt1_rad ..., det_ratio) wherever the quantity is the
same, plus t_us, seq, sysid, mode and armed, so ``tiltrotor-sitl analyze`` and the paper
figures apply to a logged flight as to a headless run.

The output: ``--out`` names the log; its suffix is the format (``.parquet``, ``.csv`` or
``.mcap``, the channels of ``tiltrotor-sitl view``: see ``telemetry/foxglove_channels.py``;
anything else, or a ``--format`` that disagrees, is refused).  An existing path is refused
unless ``--resume`` is given and it is a log of this schema (then new rows are appended: see
``log_writers``); an output that is one of the inputs (``--tlog``, ``--zenoh-config``) is
refused, also through a link.

Every Zenoh sample is checked before it is written (``log_schema``): a bad one is counted
(``bad_samples`` and its reason in the sidecar) and never written; a duplicate ``seq`` with
different content is a conflict (``log_recorder``).  Nothing received and valid is lost:
rows are written every ``--flush-s`` seconds (or every ``MAX_ROWS_IN_MEMORY`` rows), and on
Ctrl-C, SIGTERM, SIGHUP (the terminal closed) or SIGQUIT the rest is written and the file
closed.  A failed write (a full disk) stops the recording: what is on disk stays whole (CSV
cut back to its last complete line, Parquet parts complete), the stop line says what was
lost, and the exit code is 1.  A sidecar ``<log>.meta.json``, rewritten at every flush, says
how many samples were received and written, the gaps by sequence number, and how many rows
at most were still in memory (what a hard kill, e.g. SIGKILL, could lose).  Status events
(mode changes, STATUSTEXT) go to ``<log>.events.jsonl``.  ``--max-mb`` caps the log and its
sidecars together (default 1024 MB, as ``run --max-log-mb``): reaching it ends the recording
like ``--duration`` does, exit 0, and the stop line says so (``log_recorder``, "Size cap").
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from ..argtypes import plain_text, positive_float as _positive_float, sysid_or_all
from ..errors import CliError
from ..telemetry.log_recorder import (  # noqa: F401  (SequenceTracker, Verdict: re-exported)
    DEFAULT_MAX_MB, Recorder, SequenceTracker, Verdict, log_bytes_on_disk, sidecar_paths)
from ..telemetry.log_schema import LOG_COLUMN_NAMES, LOG_COLUMNS_TYPED, LOG_SCHEMA  # noqa: F401  (re-exported)
from ..telemetry.log_sources import DEFAULT_CONNECT, mavlink_samples, zenoh_samples
from ..telemetry.log_writers import DiskError, check_resumable

DEFAULT_FLUSH_S = 1.0
#: how long to wait for a first sample before giving up (wall seconds)
DEFAULT_WAIT_S = 15.0
#: the formats a suffix names
FORMATS = {".parquet": "parquet", ".csv": "csv", ".mcap": "mcap"}
#: the signals that stop a recording cleanly (SIGHUP: the terminal closed; SIGQUIT: Ctrl-\)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("log", help="record telemetry (Zenoh, MAVLink or a .tlog) into Parquet or CSV",
                       description=plain_text(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_argument_group("source (default: Zenoh, connecting to tcp/127.0.0.1:7447)")
    src.add_argument("--zenoh-connect", metavar="ENDPOINT", action="append", default=[],
                     help="Zenoh endpoint of the service or of a router (repeatable)")
    src.add_argument("--zenoh-config", metavar="FILE", help="Zenoh's own JSON5 session configuration")
    src.add_argument("--mavlink", metavar="URL", help="record a live MAVLink link instead (e.g. udpin:127.0.0.1:14550)")
    src.add_argument("--tlog", metavar="FILE", help="convert a MAVLink .tlog instead")
    p.add_argument("--prefix", default="tiltrotor", help="Zenoh key prefix (default: tiltrotor)")
    p.add_argument("--sysid", type=sysid_or_all, default=1, help="system id to record, or '*' for all (default: 1)")
    p.add_argument("--out", type=Path, default=None,
                   help="log file, .parquet, .csv or .mcap (default: runs/telemetry-<time>.parquet); must not exist "
                        "unless --resume")
    p.add_argument("--format", choices=("parquet", "csv", "mcap"), default=None,
                   help="file format; must agree with the --out suffix, which decides it")
    p.add_argument("--resume", action="store_true",
                   help="append to an existing log of this schema at --out (a CSV with the same header, "
                        "a Parquet file or part directory) instead of refusing it")
    stop = p.add_argument_group("when to stop (default: Ctrl-C, SIGTERM, SIGHUP or SIGQUIT)")
    stop.add_argument("--duration", type=_positive_float, metavar="S", help="stop after S wall-clock seconds")
    stop.add_argument("--samples", type=_count, metavar="N", help="stop after N state samples")
    stop.add_argument("--until-gone", action="store_true",
                      help="stop when the vehicle's liveliness token <prefix>/<sysid>/alive disappears (Zenoh)")
    stop.add_argument("--max-mb", type=_positive_float, default=DEFAULT_MAX_MB, metavar="MB",
                      help=f"stop once the log and its sidecars reach MB megabytes on disk (default {DEFAULT_MAX_MB:g}; "
                           "checked at each flush, so passed by at most one flush)")
    p.add_argument("--wait", type=_positive_float, default=DEFAULT_WAIT_S, metavar="S",
                   help=f"fail if no sample arrives within S seconds (default {DEFAULT_WAIT_S:g}; live sources)")
    p.add_argument("--flush-s", type=_positive_float, default=DEFAULT_FLUSH_S, metavar="S",
                   help=f"write buffered rows every S seconds (default {DEFAULT_FLUSH_S:g})")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=log_main)


# ------------------------------------------------------------------ the output path
def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def check_output(args: argparse.Namespace) -> tuple[Path, str]:
    """The log path and its format, or CliError saying why that path cannot be written."""
    out = args.out if args.out is not None else Path("runs") / time.strftime("telemetry-%Y%m%d-%H%M%S.parquet")
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise CliError(f"--out {out}: the suffix names the format: use .parquet, .csv or .mcap"
                       + (f" (not {out.suffix!r})" if out.suffix else " (it has none)"))
    fmt = FORMATS[suffix]
    if args.format is not None and args.format != fmt:
        raise CliError(f"--out {out} is {fmt} by its suffix but --format says {args.format}: ambiguous")
    outputs = [out, *sidecar_paths(out).values()]
    for flag, given in (("--tlog", args.tlog), ("--zenoh-config", args.zenoh_config), ("--mavlink", args.mavlink)):
        if given and (flag != "--mavlink" or Path(given).exists()):
            for o in outputs:
                if _same_file(o, Path(given)):
                    raise CliError(f"--out {out}: {o.name} would overwrite the input {flag} {given}")
    exists = out.exists() or out.is_symlink()
    if exists and not args.resume:
        kind = "a tiltrotor log: --resume appends to it" if not check_resumable(out, fmt) else "not a log of this schema"
        raise CliError(f"--out {out} exists ({kind}); choose a new path")
    if exists:
        why = check_resumable(out, fmt)
        if why:
            raise CliError(f"--out {out}: cannot resume: it {why}")
    else:
        stale = [p.name for kind, p in sidecar_paths(out).items() if kind != "meta.json" and p.exists()]
        if stale:
            raise CliError(f"--out {out}: {stale[0]} exists without its log; remove it or choose a new path")
    return out, fmt


# ------------------------------------------------------------------ the command
def _print(*parts, file=None) -> None:
    """Print, surviving a closed terminal or pipe (SIGHUP's usual company): the log is what matters."""
    stream = file or sys.stdout
    try:
        print(*parts, file=stream, flush=True)
    except (OSError, ValueError):
        try:  # nobody reads any more: stop Python's exit-time flush from failing too
            os.dup2(os.open(os.devnull, os.O_WRONLY), stream.fileno())
        except (OSError, ValueError):
            pass


def log_main(args: argparse.Namespace) -> int:
    sources = [s for s in (args.mavlink, args.tlog) if s]
    if len(sources) > 1 or (sources and (args.zenoh_connect or args.zenoh_config)):
        raise CliError("choose one source: Zenoh (--zenoh-connect/--zenoh-config), --mavlink or --tlog")
    if args.tlog and not Path(args.tlog).is_file():
        raise CliError(f"--tlog {args.tlog}: no such file")
    out, fmt = check_output(args)
    held = log_bytes_on_disk(out) if args.resume else 0
    if held >= args.max_mb * (1 << 20):
        raise CliError(f"--out {out}: it and its sidecars already hold {held:,} bytes, "
                       f"at or over --max-mb {args.max_mb:g}: raise --max-mb or choose a new path")
    source = (f"tlog:{args.tlog}" if args.tlog else f"mavlink:{args.mavlink}" if args.mavlink else
              f"zenoh:{','.join(args.zenoh_connect) or (args.zenoh_config or DEFAULT_CONNECT)}"
              f" {args.prefix}/{args.sysid}/state")

    stop_signal: list[str] = []

    def on_signal(signum, _frame):
        stop_signal.append(signal.Signals(signum).name)

    old = {s: signal.signal(s, on_signal) for s in STOP_SIGNALS}
    try:
        try:
            import orjson
            recorder = Recorder(out, fmt, source, args.flush_s, resume=args.resume, dumps=orjson.dumps,
                                max_mb=args.max_mb)
        except (OSError, DiskError) as exc:
            raise CliError(f"cannot write {out}: {getattr(exc, 'strerror', None) or exc}") from None
        status = _record(args, recorder, bool(sources), stop_signal)
        summary = recorder.close(status)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    _print(stop_line(summary, out, getattr(recorder, "mavlink_loss", None)))
    if summary["samples_received"] == 0 and not recorder.disk_error:
        _print(f"log: no LOCAL_POSITION_NED of system {args.sysid} in {args.tlog}" if args.tlog else
               f"log: no state sample received from {source} within {args.wait:g} s "
               "(is the service running? same --prefix and --sysid?)", file=sys.stderr)
        return 1
    return 1 if recorder.disk_error else 0


def _record(args: argparse.Namespace, recorder: Recorder, mavlink: bool, stop_signal: list[str]) -> str:
    """Run the source until a stop condition; the status for the stop line."""
    t_start = last_report = time.monotonic()
    say = (lambda *a: None) if args.quiet else _print
    say(f"log: recording {recorder.source} into {recorder.out} ({recorder.writer.fmt}); Ctrl-C stops"
        + (f"; resuming after {recorder.writer.rows_before} rows" if args.resume and recorder.writer.rows_before else ""))

    def should_stop() -> bool:
        return bool(stop_signal) or recorder.vehicle_gone or recorder.disk_error is not None or bool(recorder.full) or (
            args.samples is not None and recorder.state_samples >= args.samples) or (
            args.duration is not None and time.monotonic() - t_start >= args.duration)

    gen = (mavlink_samples if mavlink else zenoh_samples)(args, recorder, should_stop)
    try:
        for _ in gen:
            if recorder.due():
                try:
                    recorder.flush()
                except DiskError as exc:
                    recorder.fail(exc)
            now = time.monotonic()
            if recorder.state_samples == 0 and not args.tlog and now - t_start > args.wait:
                return "no samples"
            if now - last_report >= 5.0:
                last_report = now
                say(f"log: {recorder.state_samples} samples, {recorder.summary()['missing_by_sequence']} missing")
            if should_stop():
                break
    except CliError:
        recorder.close("failed to start")
        if not args.resume:
            recorder.discard()  # nothing was recorded: leave no log behind that a retry would trip on
        raise
    finally:
        gen.close()
    if stop_signal:
        return f"stopped by {stop_signal[0]}"
    if recorder.vehicle_gone:
        return "vehicle gone (liveliness token removed)"
    if recorder.full:
        return recorder.full
    return "complete"


def stop_line(summary: dict, out: Path, mav_loss: int | None) -> str:
    """The one line a recording ends with: what is on disk, what was missed, what was refused."""
    lost = f", {mav_loss} MAVLink packets lost by sequence" if mav_loss else ""
    refused = []
    if summary["bad_samples"]:
        refused.append(f"{summary['bad_samples']} bad samples not written")
    if summary["seq_conflicts"]:
        refused.append(f"{summary['seq_conflicts']} seq conflicts (the first sample of each seq is in the table"
                       + (f", the others in {summary['conflicts_file']}" if summary["conflicts_file"] else "") + ")")
    if summary["duplicates"]:
        refused.append(f"{summary['duplicates']} duplicates dropped")
    gaps = sum(v["gap_count"] for v in summary["state"].values())
    return (f"log: {summary['samples_written']} samples written to {out}; {summary['missing_by_sequence']} missing "
            f"by sequence in {gaps} gap(s){lost}; " + "".join(r + "; " for r in refused) + summary["status"])
