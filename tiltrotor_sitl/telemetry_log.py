"""``tiltrotor-sitl log``: record a vehicle's telemetry into a columnar log (Parquet or CSV).

Sources:

* Zenoh (default): subscribes to ``<prefix>/<sysid>/state`` and ``.../status``, connecting to
  ``tcp/127.0.0.1:7447`` (the first service's embedded peer) unless ``--zenoh-connect`` or
  ``--zenoh-config`` says otherwise;
* ``--mavlink URL``: a live MAVLink link (pymavlink URL, e.g. ``udpin:127.0.0.1:14550``);
* ``--tlog FILE``: a MAVLink telemetry log written by the service or MAVProxy.

The columns are those of the core's state table (``kernel.LOG_COLUMNS``: t_s, x_m ...,
ref_x_m ..., err_m, rotor1_rad_s ..., tilt1_rad ..., det_ratio) wherever the quantity is the
same, plus t_us, seq, sysid, mode and armed, so ``tiltrotor-sitl analyze`` and the paper
figures apply to a logged flight as to a headless run.

Nothing received is lost: rows are written every ``--flush-s`` seconds (a Parquet row
group, or CSV lines), and on Ctrl-C / SIGTERM the rest is written and the file closed.
A sidecar ``<log>.meta.json``, rewritten at every flush, says how many samples were received
and written, the gaps found by sequence number, and how many rows at most were still in
memory (what a hard kill, e.g. SIGKILL, could lose).  Status events (mode changes,
STATUSTEXT) go to ``<log>.events.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

from .cli_core import _positive_float  # the CLI's "finite number > 0"
from .errors import CliError

LOG_SCHEMA = "tiltrotor.log/1"
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
DEFAULT_FLUSH_S = 1.0
#: how long to wait for a first sample before giving up (wall seconds)
DEFAULT_WAIT_S = 15.0
#: at most this many gap records are listed in the sidecar (all are counted)
MAX_GAP_RECORDS = 1000


# ------------------------------------------------------------------ columns
def _columns() -> tuple[list[tuple[str, str]], tuple[str, ...]]:
    from .zenoh_pub import STATE_FIELDS
    typed = [("t_us", "int64"), ("seq", "int64"), ("sysid", "int32")]
    typed += [(name, "int64" if name == "saturated_steps" else "float64") for name in STATE_FIELDS]
    typed += [("mode", "string"), ("armed", "bool"), ("landed_state", "string"), ("failsafe", "string")]
    return typed, STATE_FIELDS


LOG_COLUMNS_TYPED, _STATE_FIELDS = _columns()
LOG_COLUMN_NAMES = tuple(name for name, _ in LOG_COLUMNS_TYPED)


# ------------------------------------------------------------------ gap counting
@dataclass
class SequenceTracker:
    """Counts samples and the gaps in a per-topic sequence number (one tracker per vehicle).

    A sample whose seq is not last+1 opens a gap of (seq - last - 1) missing samples; a seq
    that goes backwards is counted as a restart (the publisher restarted), not as a gap."""

    received: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    missing: int = 0
    restarts: int = 0
    duplicates: int = 0
    gaps: list[dict[str, int]] = field(default_factory=list)

    def add(self, seq: int) -> bool:
        """Record ``seq``; False for a duplicate (already seen; the caller drops it)."""
        if self.last_seq is None:
            self.first_seq = self.last_seq = seq
            self.received = 1
            return True
        if seq == self.last_seq:
            self.duplicates += 1
            return False
        if seq < self.last_seq:
            self.restarts += 1
        elif seq > self.last_seq + 1:
            n = seq - self.last_seq - 1
            self.missing += n
            if len(self.gaps) < MAX_GAP_RECORDS:
                self.gaps.append({"after_seq": self.last_seq, "missing": n})
        self.last_seq = seq
        self.received += 1
        return True

    def as_dict(self) -> dict[str, Any]:
        return {"received": self.received, "first_seq": self.first_seq, "last_seq": self.last_seq,
                "missing": self.missing, "gap_count": len(self.gaps) if self.missing else 0,
                "gaps": self.gaps, "restarts": self.restarts, "duplicates": self.duplicates}


# ------------------------------------------------------------------ writers
class ColumnarWriter:
    """Rows in memory, written out at every flush, so that a hard kill loses only what was
    buffered since the last flush (the sidecar says how much that can be).

    CSV: lines appended and flushed.  Parquet keeps its index in a footer written at close, so
    one growing file would be unreadable after a SIGKILL.  While recording, the ``.parquet``
    path is therefore a *directory* holding one complete part file per flush (each written
    under a dot-name and renamed, so a reader never sees half a part): pyarrow, pandas, polars
    and DuckDB read such a directory as one table.  ``close`` compacts the parts into a single
    ``.parquet`` file (written aside, then swapped in) with the run's summary in its metadata."""

    def __init__(self, path: Path, fmt: str):
        self.path = path
        self.fmt = fmt
        self.rows: list[dict[str, Any]] = []
        self.written = 0
        self.max_buffered = 0
        self.parts = 0
        self._csv_file = None
        path.parent.mkdir(parents=True, exist_ok=True)
        if fmt == "parquet":
            import pyarrow as pa
            import pyarrow.parquet as pq
            self._pa, self._pq = pa, pq
            types = {"int64": pa.int64(), "int32": pa.int32(), "float64": pa.float64(),
                     "string": pa.string(), "bool": pa.bool_()}
            self._schema = pa.schema([(n, types[t]) for n, t in LOG_COLUMNS_TYPED],
                                     metadata={"tiltrotor.schema": LOG_SCHEMA})
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
            path.mkdir()
            self._write_part([])  # an empty but valid table from the start
        else:
            import csv
            self._csv_file = open(path, "w", newline="", encoding="utf-8")
            self._csv = csv.writer(self._csv_file)
            self._csv.writerow(LOG_COLUMN_NAMES)
            self._csv_file.flush()

    def _write_part(self, rows: list[dict[str, Any]]) -> None:
        arrays = [self._pa.array([r.get(name) for r in rows], type=self._schema.field(name).type)
                  for name in LOG_COLUMN_NAMES]
        name = f"part-{self.parts:06d}.parquet"
        tmp = self.path / f".{name}.tmp"
        self._pq.write_table(self._pa.Table.from_arrays(arrays, schema=self._schema), str(tmp), compression="zstd")
        os.replace(tmp, self.path / name)
        self.parts += 1

    def append(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        if len(self.rows) > self.max_buffered:
            self.max_buffered = len(self.rows)

    def flush(self) -> int:
        rows, self.rows = self.rows, []
        if not rows:
            return 0
        if self.fmt == "parquet":
            self._write_part(rows)
        else:
            get = [(name, typ) for name, typ in LOG_COLUMNS_TYPED]
            for r in rows:
                self._csv.writerow(["" if r.get(n) is None else (repr(r[n]) if t == "float64" else r[n])
                                    for n, t in get])
            self._csv_file.flush()
        self.written += len(rows)
        return len(rows)

    def close(self, metadata: dict[str, Any]) -> None:
        self.flush()
        if self.fmt == "parquet" and self.path.is_dir():
            table = self._pq.read_table(str(self.path), schema=self._schema)
            meta = dict(self._schema.metadata or {})
            meta[b"tiltrotor.log_summary"] = json.dumps(metadata).encode()
            compact = self.path.with_name(f".{self.path.name}.compact")
            self._pq.write_table(table.replace_schema_metadata(meta), str(compact), compression="zstd")
            shutil.rmtree(self.path)
            os.replace(compact, self.path)
        if self._csv_file is not None:
            self._csv_file.close()
            self._csv_file = None


def _atomic_write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


# ------------------------------------------------------------------ the recorder
class Recorder:
    """Feeds decoded samples into the writer, counts them, writes the sidecar at each flush."""

    def __init__(self, out: Path, fmt: str, source: str, flush_s: float):
        self.out = out
        self.meta_path = out.with_name(out.name + ".meta.json")
        self.events_path = out.with_name(out.name + ".events.jsonl")
        self.writer = ColumnarWriter(out, fmt)
        self.events = open(self.events_path, "w", encoding="utf-8")
        self.source = source
        self.flush_s = flush_s
        self.trackers: dict[int, SequenceTracker] = {}
        self.status_trackers: dict[int, SequenceTracker] = {}
        self.bad_samples = 0
        self.schema_warnings: set[str] = set()
        self.started_wall = time.time()
        self.first_t_us: int | None = None
        self.last_t_us: int | None = None
        self.status = "recording"
        self._last_flush = time.monotonic()
        self.write_meta()

    @property
    def state_samples(self) -> int:
        return sum(t.received for t in self.trackers.values())

    def add_state(self, row: dict[str, Any]) -> None:
        sysid = int(row.get("sysid") or 0)
        tracker = self.trackers.setdefault(sysid, SequenceTracker())
        if not tracker.add(int(row["seq"])):
            return
        t_us = row.get("t_us")
        if t_us is not None:
            if self.first_t_us is None:
                self.first_t_us = int(t_us)
            self.last_t_us = int(t_us)
        self.writer.append(row)

    def add_event(self, event: dict[str, Any]) -> None:
        sysid = int(event.get("sysid") or 0)
        if "seq" in event:
            self.status_trackers.setdefault(sysid, SequenceTracker()).add(int(event["seq"]))
        self.events.write(json.dumps(event) + "\n")

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        self._last_flush = time.monotonic()
        self.writer.flush()
        self.events.flush()
        self.write_meta()

    def summary(self) -> dict[str, Any]:
        missing = sum(t.missing for t in self.trackers.values())
        return {
            "schema": LOG_SCHEMA, "log": self.out.name, "format": self.writer.fmt, "source": self.source,
            "status": self.status, "started_unix_s": self.started_wall,
            "samples_received": self.state_samples, "samples_written": self.writer.written,
            "missing_by_sequence": missing,
            # a hard kill (SIGKILL, power loss) loses what was not yet flushed: at most this
            "rows_in_memory_now": len(self.writer.rows),
            "max_rows_in_memory": self.writer.max_buffered,
            "flush_interval_s": self.flush_s,
            "first_t_us": self.first_t_us, "last_t_us": self.last_t_us,
            "bad_samples": self.bad_samples,
            "schema_warnings": sorted(self.schema_warnings),
            "state": {str(k): v.as_dict() for k, v in sorted(self.trackers.items())},
            "status_events": {str(k): v.as_dict() for k, v in sorted(self.status_trackers.items())},
        }

    def write_meta(self) -> None:
        _atomic_write_json(self.meta_path, self.summary())

    def close(self, status: str) -> dict[str, Any]:
        self.status = status
        summary = self.summary()
        summary["samples_written"] = self.writer.written + len(self.writer.rows)
        summary["rows_in_memory_now"] = 0
        self.writer.close(summary)
        self.events.close()
        self.write_meta()
        return self.summary()


# ------------------------------------------------------------------ Zenoh source
def _zenoh_samples(args: argparse.Namespace, recorder: Recorder, stop: Callable[[], bool]) -> Iterator[None]:
    """Receive Zenoh samples into the recorder; yields after each batch so the caller can stop."""
    import orjson
    import zenoh

    from .zenoh_pub import build_config, check_prefix, open_session
    prefix = check_prefix(args.prefix)
    sysid = str(args.sysid)
    if args.zenoh_config:
        config = build_config(config_file=args.zenoh_config, connect=args.zenoh_connect)
    else:
        config = build_config(mode="client", connect=args.zenoh_connect or [DEFAULT_CONNECT])
    session = open_session(config, "logger")
    try:
        # a deep FIFO: the network thread never waits for us, and a burst is absorbed
        state_sub = session.declare_subscriber(f"{prefix}/{sysid}/state", zenoh.handlers.FifoChannel(1 << 17))
        status_sub = session.declare_subscriber(f"{prefix}/{sysid}/status", zenoh.handlers.FifoChannel(1 << 12))
        alive_sub = session.liveliness().declare_subscriber(f"{prefix}/{sysid}/alive", history=True)
        seen_alive = False
        loads = orjson.loads
        while not stop():
            got = 0
            while got < 5000:
                s = state_sub.try_recv()
                if s is None:
                    break
                got += 1
                try:
                    d = loads(s.payload.to_bytes())
                    schema = d.get("schema", "")
                    if not str(schema).startswith("tiltrotor.state/1") and schema not in recorder.schema_warnings:
                        recorder.schema_warnings.add(str(schema))
                        print(f"log: warning: state schema {schema!r}, expected tiltrotor.state/1; "
                              "known fields are kept", file=sys.stderr)
                    recorder.add_state(d)
                except Exception:
                    recorder.bad_samples += 1
            while (s := status_sub.try_recv()) is not None:
                try:
                    recorder.add_event(loads(s.payload.to_bytes()))
                except Exception:
                    recorder.bad_samples += 1
            while (a := alive_sub.try_recv()) is not None:
                alive = a.kind == zenoh.SampleKind.PUT
                if alive:
                    seen_alive = True
                recorder.add_event({"event": "liveliness", "key": str(a.key_expr), "alive": alive,
                                    "wall_unix_s": time.time()})
                if not alive and args.until_gone and seen_alive:
                    recorder.vehicle_gone = True
            yield
            if got == 0:
                time.sleep(0.002)
    finally:
        try:
            session.close()
        except Exception:
            pass


# ------------------------------------------------------------------ MAVLink source
def _mavlink_rows(conn, sysid: int | None, is_file: bool) -> Iterator[dict[str, Any] | None]:
    """Rows from a pymavlink connection: one per LOCAL_POSITION_NED, the other fields the
    latest of ATTITUDE, POSITION_TARGET_LOCAL_NED and HEARTBEAT (sample and hold).
    Frames: MAVLink NED/FRD -> the state table's ENU/FLU via frames.py."""
    from pymavlink import mavutil

    from . import frames
    from .mavlink import px4
    latest: dict[str, Any] = {"mode": "", "armed": False}
    seq = 0
    while True:
        msg = conn.recv_match() if is_file else conn.recv_match(blocking=False)
        if msg is None:
            if is_file:
                return
            yield None
            continue
        if sysid is not None and msg.get_srcSystem() != sysid:
            continue
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            if msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4:  # PX4 names, as the Zenoh state has
                latest["mode"] = px4.decode(*px4.decode_custom_mode(msg.custom_mode)) or "UNKNOWN"
            else:
                latest["mode"] = mavutil.mode_string_v10(msg)
            latest["armed"] = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "ATTITUDE":
            q_ned = frames.matrix_to_quat(frames.matrix_from_euler_zyx(msg.roll, msg.pitch, msg.yaw))
            q = frames.quat_ned_frd_to_enu_flu(q_ned)
            phi, theta, psi = frames.euler_zyx_from_matrix(frames.quat_to_matrix(q))
            p, qq, r = frames.frd_to_flu((msg.rollspeed, msg.pitchspeed, msg.yawspeed))
            latest.update(roll_rad=phi, pitch_rad=theta, yaw_rad=psi, qw=q[0], qx=q[1], qy=q[2], qz=q[3],
                          p_rad_s=p, q_rad_s=qq, r_rad_s=r)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            rp = frames.ned_to_enu((msg.x, msg.y, msg.z))
            rv = frames.ned_to_enu((msg.vx, msg.vy, msg.vz))
            latest.update(ref_x_m=rp[0], ref_y_m=rp[1], ref_z_m=rp[2], ref_vx_m_s=rv[0], ref_vy_m_s=rv[1],
                          ref_vz_m_s=rv[2], ref_yaw_rad=frames.yaw_ned_to_enu(msg.yaw))
        elif kind == "LOCAL_POSITION_NED":
            p = frames.ned_to_enu((msg.x, msg.y, msg.z))
            v = frames.ned_to_enu((msg.vx, msg.vy, msg.vz))
            row = dict(latest)
            row.update(t_us=int(msg.time_boot_ms) * 1000, t_s=msg.time_boot_ms * 1e-3, seq=seq,
                       sysid=msg.get_srcSystem(), x_m=float(p[0]), y_m=float(p[1]), z_m=float(p[2]),
                       vx_m_s=float(v[0]), vy_m_s=float(v[1]), vz_m_s=float(v[2]))
            if "ref_x_m" in latest:
                ex, ey, ez = (latest["ref_x_m"] - p[0], latest["ref_y_m"] - p[1], latest["ref_z_m"] - p[2])
                row.update(err_x_m=float(ex), err_y_m=float(ey), err_z_m=float(ez),
                           err_m=math.sqrt(ex * ex + ey * ey + ez * ez))
            seq += 1
            yield {k: (float(x) if hasattr(x, "dtype") else x) for k, x in row.items()}


def _mavlink_samples(args: argparse.Namespace, recorder: Recorder, stop: Callable[[], bool]) -> Iterator[None]:
    from pymavlink import mavutil
    source = args.tlog or args.mavlink
    try:
        conn = mavutil.mavlink_connection(source, dialect="common", robust_parsing=True)
    except Exception as exc:
        raise CliError(f"cannot open {source}: {exc}") from None
    try:
        for row in _mavlink_rows(conn, args.sysid if args.sysid != "*" else None, bool(args.tlog)):
            if stop():
                return
            if row is None:
                time.sleep(0.002)
            else:
                recorder.add_state(row)
            yield
    finally:
        recorder.mavlink_loss = int(getattr(conn, "mav_loss", 0))
        conn.close()


# ------------------------------------------------------------------ the command
def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def _sysid(text: str) -> int | str:
    if text == "*":
        return "*"
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a system id (1..255) or '*', got {text!r}") from None
    if not 1 <= v <= 255:
        raise argparse.ArgumentTypeError(f"a system id is 1..255, got {v}")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("log", help="record telemetry (Zenoh, MAVLink or a .tlog) into Parquet or CSV",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_argument_group("source (default: Zenoh, connecting to tcp/127.0.0.1:7447)")
    src.add_argument("--zenoh-connect", metavar="ENDPOINT", action="append", default=[],
                     help="Zenoh endpoint of the service or of a router (repeatable)")
    src.add_argument("--zenoh-config", metavar="FILE", help="Zenoh's own JSON5 session configuration")
    src.add_argument("--mavlink", metavar="URL", help="record a live MAVLink link instead (e.g. udpin:127.0.0.1:14550)")
    src.add_argument("--tlog", metavar="FILE", help="convert a MAVLink .tlog instead")
    p.add_argument("--prefix", default="tiltrotor", help="Zenoh key prefix (default: tiltrotor)")
    p.add_argument("--sysid", type=_sysid, default=1, help="system id to record, or '*' for all (default: 1)")
    p.add_argument("--out", type=Path, default=None,
                   help="log file, .parquet or .csv (default: runs/telemetry-<time>.parquet)")
    p.add_argument("--format", choices=("parquet", "csv"), default=None,
                   help="file format (default: from the --out suffix, else parquet)")
    stop = p.add_argument_group("when to stop (default: Ctrl-C or SIGTERM)")
    stop.add_argument("--duration", type=_positive_float, metavar="S", help="stop after S wall-clock seconds")
    stop.add_argument("--samples", type=_count, metavar="N", help="stop after N state samples")
    stop.add_argument("--until-gone", action="store_true",
                      help="stop when the vehicle's liveliness token <prefix>/<sysid>/alive disappears (Zenoh)")
    p.add_argument("--wait", type=_positive_float, default=DEFAULT_WAIT_S, metavar="S",
                   help=f"fail if no sample arrives within S seconds (default {DEFAULT_WAIT_S:g}; live sources)")
    p.add_argument("--flush-s", type=_positive_float, default=DEFAULT_FLUSH_S, metavar="S",
                   help=f"write buffered rows every S seconds (default {DEFAULT_FLUSH_S:g})")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=log_main)


def _output(args: argparse.Namespace) -> tuple[Path, str]:
    out = args.out
    if out is None:
        out = Path("runs") / time.strftime("telemetry-%Y%m%d-%H%M%S.parquet")
    fmt = args.format or ("csv" if out.suffix.lower() == ".csv" else "parquet")
    return out, fmt


def log_main(args: argparse.Namespace) -> int:
    sources = [s for s in (args.mavlink, args.tlog) if s]
    if len(sources) > 1 or (sources and (args.zenoh_connect or args.zenoh_config)):
        raise CliError("choose one source: Zenoh (--zenoh-connect/--zenoh-config), --mavlink or --tlog")
    if args.tlog and not Path(args.tlog).is_file():
        raise CliError(f"--tlog {args.tlog}: no such file")
    out, fmt = _output(args)
    source = (f"tlog:{args.tlog}" if args.tlog else f"mavlink:{args.mavlink}" if args.mavlink else
              f"zenoh:{','.join(args.zenoh_connect) or (args.zenoh_config or DEFAULT_CONNECT)}"
              f" {args.prefix}/{args.sysid}/state")

    stop_signal: list[str] = []

    def on_signal(signum, _frame):
        stop_signal.append(signal.Signals(signum).name)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            recorder = Recorder(out, fmt, source, args.flush_s)
        except OSError as exc:
            raise CliError(f"cannot write {out}: {exc.strerror or exc}") from None
        recorder.vehicle_gone = False
        t_start = time.monotonic()
        say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
        say(f"log: recording {source} into {out} ({fmt}); Ctrl-C stops")

        def should_stop() -> bool:
            return bool(stop_signal) or recorder.vehicle_gone or (
                args.samples is not None and recorder.state_samples >= args.samples) or (
                args.duration is not None and time.monotonic() - t_start >= args.duration)

        gen = _mavlink_samples if sources else _zenoh_samples
        status = "complete"
        last_report = time.monotonic()
        try:
            for _ in gen(args, recorder, should_stop):
                recorder.maybe_flush()
                now = time.monotonic()
                if recorder.state_samples == 0 and not args.tlog and now - t_start > args.wait:
                    status = "no samples"
                    break
                if now - last_report >= 5.0:
                    last_report = now
                    say(f"log: {recorder.state_samples} samples, {recorder.summary()['missing_by_sequence']} missing")
                if should_stop():
                    break
        except CliError:
            recorder.close("failed to start")
            raise
        if stop_signal:
            status = f"stopped by {stop_signal[0]}"
        elif recorder.vehicle_gone:
            status = "vehicle gone (liveliness token removed)"
        summary = recorder.close(status)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    mav_loss = getattr(recorder, "mavlink_loss", None)
    lost = f", {mav_loss} MAVLink packets lost by sequence" if mav_loss else ""
    print(f"log: {summary['samples_written']} samples written to {out}; "
          f"{summary['missing_by_sequence']} missing by sequence in "
          f"{sum(v['gap_count'] for v in summary['state'].values())} gap(s){lost}; {status}", flush=True)
    if summary["samples_received"] == 0:
        print(f"log: no state sample received from {source} within {args.wait:g} s "
              "(is the service running? same --prefix and --sysid?)", file=sys.stderr)
        return 1
    return 0
