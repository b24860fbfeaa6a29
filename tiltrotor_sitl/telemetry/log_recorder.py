"""The logger's bookkeeping: sequence accounting per vehicle, and the recorder that checks
each sample, feeds the writer and keeps the sidecars.

**Sequence numbers.** Each vehicle's ``seq`` is tracked with a fingerprint of the last
:data:`SEQ_WINDOW` samples.  A sample whose seq was already seen is a *duplicate* if its
payload is identical (a redelivery: dropped, counted) and a *conflict* if it differs (two
publishers claim the same seq, e.g. a forger): the first sample received for a seq is the
one in the table, so the table never holds two rows with one seq; every conflicting one is
counted (``seq_conflicts``) and kept, up to :data:`MAX_CONFLICT_RECORDS`, in
``<log>.conflicts.jsonl``.  Which of them is genuine cannot be told from the data: a
deployment that needs publisher authenticity uses Zenoh access control (README, "Zenoh
access control").  A sample with a new seq below the highest seen arrived *late* (out of
order) and is written.  ``missing`` is the seq range seen minus the distinct samples
received.  A sample older than the fingerprint window (``stale``) cannot be checked and is
dropped, counted.  When the vehicle's liveliness token goes away and its seq then goes back
(the service restarted), a new *epoch* starts: its seq begins again and is not a conflict.

**Size cap** (``log --max-mb``, default :data:`DEFAULT_MAX_MB`, the same as ``run --max-log-mb``):
the log and its sidecars together.  The size on disk is read after each flush (and at the
start, for ``--resume``); once it reaches the cap the recording stops as it would at
``--duration``: what was received is written, the files are closed whole, and the stop line
and the sidecar say so.  A columnar file's size is only known once written (Parquet
compresses), so the cap can be passed by at most one flush: ``--flush-s`` of samples, and never
more than :data:`MAX_ROWS_IN_MEMORY` rows and as many event lines.
"""

from __future__ import annotations

import enum
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .log_schema import LOG_SCHEMA, decode_payload, digest, validate_state
from .log_writers import AppendFile, ColumnarWriter, DiskError, atomic_write_json
from .recorder import DEFAULT_MAX_LOG_MB as DEFAULT_MAX_MB

#: fingerprints kept per vehicle (about 150 B each: 2.5 MB per vehicle at most)
SEQ_WINDOW = 1 << 14
#: at most this many gap records are listed in the sidecar (all are counted)
MAX_GAP_RECORDS = 1000
#: at most this many conflicting samples are kept in <log>.conflicts.jsonl (all are counted)
MAX_CONFLICT_RECORDS = 1000
#: rows held in memory before a flush is forced, whatever --flush-s says
MAX_ROWS_IN_MEMORY = 50_000
#: at most this many distinct bad-sample reasons are listed (all samples are counted)
MAX_REASONS = 64


class Verdict(enum.Enum):
    NEW = "new"
    DUPLICATE = "duplicate"
    CONFLICT = "conflict"
    STALE = "stale"


@dataclass
class SequenceTracker:
    """Counts one vehicle's samples by sequence number (see the module docstring)."""

    received: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    restarts: int = 0
    duplicates: int = 0
    conflicts: int = 0
    late: int = 0
    stale: int = 0
    gaps: list[dict[str, int]] = field(default_factory=list)
    _missing_before: int = 0
    _unique: int = 0
    _seen: dict[int, int | None] = field(default_factory=dict)
    _evicted_max: int = -1
    #: the publisher's liveliness token went away: a seq that goes back starts a new epoch
    epoch_pending: bool = False

    @property
    def missing(self) -> int:
        now = 0 if self.last_seq is None else self.last_seq - self.first_seq + 1 - self._unique
        return self._missing_before + now

    def add(self, seq: int, fingerprint: int | None = None) -> Verdict:
        if self.epoch_pending:
            self.epoch_pending = False
            if self.last_seq is not None and seq <= self.last_seq:  # it restarted (a continuing stream did not)
                self.new_epoch()
        if seq in self._seen:
            if self._seen[seq] == fingerprint:
                self.duplicates += 1
                return Verdict.DUPLICATE
            self.conflicts += 1
            return Verdict.CONFLICT
        if self.last_seq is None:
            self.first_seq = self.last_seq = seq
        elif seq <= self._evicted_max:
            self.stale += 1
            return Verdict.STALE
        elif seq > self.last_seq:
            if seq > self.last_seq + 1 and len(self.gaps) < MAX_GAP_RECORDS:
                self.gaps.append({"after_seq": self.last_seq, "missing": seq - self.last_seq - 1})
            self.last_seq = seq
        else:
            self.late += 1
            self.first_seq = min(self.first_seq, seq)
        self._seen[seq] = fingerprint
        if len(self._seen) > SEQ_WINDOW:
            oldest = next(iter(self._seen))
            del self._seen[oldest]
            self._evicted_max = max(self._evicted_max, oldest)
        self._unique += 1
        self.received += 1
        return Verdict.NEW

    def new_epoch(self) -> None:
        """The publisher restarted: its seq starts again."""
        if self.last_seq is None:
            return
        self._missing_before = self.missing
        self.restarts += 1
        self.first_seq = self.last_seq = None
        self._unique, self._seen, self._evicted_max = 0, {}, -1

    def as_dict(self) -> dict[str, Any]:
        return {"received": self.received, "first_seq": self.first_seq, "last_seq": self.last_seq,
                "missing": self.missing, "gap_count": len(self.gaps) if self.missing else 0,
                "gaps": self.gaps, "restarts": self.restarts, "duplicates": self.duplicates,
                "seq_conflicts": self.conflicts, "late": self.late, "stale": self.stale}


def open_writer(out: Path, fmt: str, *, resume: bool = False):
    """The table writer of a format: Parquet and CSV (log_writers), or MCAP (log_mcap)."""
    if fmt == "mcap":
        from .log_mcap import McapWriter
        return McapWriter(out, resume=resume)
    return ColumnarWriter(out, fmt, resume=resume)


def sidecar_paths(out: Path) -> dict[str, Path]:
    return {kind: out.with_name(f"{out.name}.{kind}") for kind in ("meta.json", "events.jsonl", "conflicts.jsonl")}


def log_bytes_on_disk(out: Path) -> int:
    """The log (a file, or a directory of Parquet parts) and its sidecars, in bytes."""
    total = 0
    for path in (out, *sidecar_paths(out).values()):
        try:
            if path.is_dir():
                total += sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
            elif path.exists():
                total += path.stat().st_size
        except OSError:  # a part removed under us: the next flush reads again
            pass
    return total


class Recorder:
    """Checks each sample, feeds the writer, counts, and writes the sidecar at each flush.
    Every write failure is raised as :class:`DiskError` (the caller stops the recording)."""

    def __init__(self, out: Path, fmt: str, source: str, flush_s: float, *, resume: bool = False, dumps=None,
                 max_mb: float = DEFAULT_MAX_MB):
        paths = sidecar_paths(out)
        self.max_mb = max_mb
        #: set once the files on disk reach ``max_mb`` (module doc, "Size cap"): the recording stops
        self.full: str | None = None
        self.out, self.meta_path, self.conflicts_path = out, paths["meta.json"], paths["conflicts.jsonl"]
        self.previous = _read_json(self.meta_path) if resume else None
        self.writer = open_writer(out, fmt, resume=resume)
        self.events = AppendFile(paths["events.jsonl"], resume=resume)
        self._conflict_file: AppendFile | None = None
        self._resume = resume
        self._dumps: Callable[[Any], bytes] = dumps or (lambda o: json.dumps(o).encode())
        self._event_lines: list[bytes] = []
        self._conflict_lines: list[bytes] = []
        self.conflicts_kept = 0
        self.source, self.flush_s = source, flush_s
        self.trackers: dict[int, SequenceTracker] = {}
        self.status_trackers: dict[int, SequenceTracker] = {}
        self.bad_samples = 0
        self.bad_reasons: dict[str, int] = {}
        self.bad_status_samples = 0
        self.unwritable_rows = 0
        self.schema_warnings: set[str] = set()
        self.started_wall = time.time()
        self.first_t_us: int | None = None
        self.last_t_us: int | None = None
        self.status = "recording"
        self.disk_error: str | None = None
        self.lost_rows = 0
        self.vehicle_gone = False
        self._last_flush = time.monotonic()
        self.write_meta()
        self._check_size()

    def _check_size(self) -> None:
        size = log_bytes_on_disk(self.out)
        if self.full is None and size >= self.max_mb * (1 << 20):
            self.full = f"stopped at --max-mb {self.max_mb:g} MB ({size:,} bytes on disk)"

    @property
    def state_samples(self) -> int:
        return sum(t.received for t in self.trackers.values())

    def bad(self, reason: str) -> None:
        self.bad_samples += 1
        if reason in self.bad_reasons or len(self.bad_reasons) < MAX_REASONS:
            self.bad_reasons[reason] = self.bad_reasons.get(reason, 0) + 1

    @staticmethod
    def _tracker(table: dict[int, SequenceTracker], sysid: int) -> SequenceTracker:
        return table.setdefault(sysid, SequenceTracker())

    def add_state_payload(self, payload: bytes, key_sysid: int | None, loads) -> None:
        """A state sample as received: checked, counted, written or not.  Never raises: a
        sample is data, and no data may end the recording."""
        try:
            sample, reason = decode_payload(payload, loads)
            row = None
            if reason is None:
                row, reason = validate_state(sample, key_sysid)
            if row is None:
                self.bad(reason)
                return
            if self.add_state(row, digest(payload)) is Verdict.CONFLICT and self.conflicts_kept < MAX_CONFLICT_RECORDS:
                self.conflicts_kept += 1
                self._conflict_lines.append(self._dumps({"sysid": row["sysid"], "seq": row["seq"],
                                                         "wall_unix_s": time.time(), "sample": sample}) + b"\n")
        except Exception as exc:  # a check that itself failed: still only a bad sample
            self.bad(f"payload: unreadable ({type(exc).__name__})")

    def add_state(self, row: dict[str, Any], fingerprint: int | None = None) -> Verdict:
        verdict = self._tracker(self.trackers, int(row.get("sysid") or 0)).add(int(row["seq"]), fingerprint)
        if verdict is Verdict.NEW:
            t_us = row.get("t_us")
            if t_us is not None:
                if self.first_t_us is None:
                    self.first_t_us = int(t_us)
                self.last_t_us = int(t_us)
            self.writer.append(row)
        return verdict

    def add_event_payload(self, payload: bytes, loads) -> None:
        try:
            event, reason = decode_payload(payload, loads)
            seq, sysid = (event.get("seq"), event.get("sysid")) if isinstance(event, dict) else (None, None)
            if (reason or not isinstance(event, dict) or not isinstance(sysid, int) or isinstance(sysid, bool)
                    or not isinstance(seq, int) or isinstance(seq, bool)):
                self.bad_status_samples += 1
                return
            if self._tracker(self.status_trackers, sysid).add(seq, digest(payload)) is Verdict.NEW:
                self.add_event(event)
        except Exception:
            self.bad_status_samples += 1

    def add_event(self, event: dict[str, Any]) -> None:
        self._event_lines.append(self._dumps(event) + b"\n")
        if hasattr(self.writer, "add_event"):  # MCAP: the status channel too
            self.writer.add_event(event)

    def vehicle_alive(self, sysid: int, alive: bool) -> None:
        """Liveliness of a vehicle's token: when it goes away, its next samples are a new epoch."""
        if not alive:
            for table in (self.trackers, self.status_trackers):
                if sysid in table:
                    table[sysid].epoch_pending = True

    def due(self) -> bool:
        return (time.monotonic() - self._last_flush >= self.flush_s
                or len(self.writer.rows) >= MAX_ROWS_IN_MEMORY or len(self._event_lines) >= MAX_ROWS_IN_MEMORY)

    def flush(self) -> None:
        self._last_flush = time.monotonic()
        self.unwritable_rows += self.writer.flush()
        lines, self._event_lines = b"".join(self._event_lines), []
        if lines:
            self.events.write(lines)
        lines, self._conflict_lines = b"".join(self._conflict_lines), []
        if lines:
            if self._conflict_file is None:
                self._conflict_file = AppendFile(self.conflicts_path, resume=True)
            self._conflict_file.write(lines)
        self.write_meta()
        self._check_size()

    def summary(self) -> dict[str, Any]:
        missing = sum(t.missing for t in self.trackers.values())
        w = self.writer
        return {
            "schema": LOG_SCHEMA, "log": self.out.name, "format": w.fmt, "source": self.source,
            "status": self.status, "started_unix_s": self.started_wall,
            "samples_received": self.state_samples, "samples_written": w.written,
            "missing_by_sequence": missing,
            # a hard kill (SIGKILL, power loss) loses what was not yet flushed: at most this
            "rows_in_memory_now": len(w.rows), "max_rows_in_memory": w.max_buffered,
            "flush_interval_s": self.flush_s, "max_rows_in_memory_bound": MAX_ROWS_IN_MEMORY,
            "first_t_us": self.first_t_us, "last_t_us": self.last_t_us,
            "bad_samples": self.bad_samples, "bad_sample_reasons": dict(sorted(self.bad_reasons.items())),
            "bad_status_samples": self.bad_status_samples, "unwritable_rows": self.unwritable_rows,
            "seq_conflicts": sum(t.conflicts for t in self.trackers.values()),
            "conflicts_file": self.conflicts_path.name if self.conflicts_kept else None,
            "duplicates": sum(t.duplicates for t in self.trackers.values()),
            "schema_warnings": sorted(self.schema_warnings),
            "disk_error": self.disk_error,
            "max_mb": self.max_mb, "size_cap_reached": self.full,
            "resumed": None if not self._resume else {
                "rows_before": w.rows_before, "torn_bytes_cut": w.torn_bytes_cut,
                "previous_status": (self.previous or {}).get("status"),
                "previous_samples_written": (self.previous or {}).get("samples_written")},
            "state": {str(k): v.as_dict() for k, v in sorted(self.trackers.items())},
            "status_events": {str(k): v.as_dict() for k, v in sorted(self.status_trackers.items())},
        }

    def write_meta(self) -> None:
        atomic_write_json(self.meta_path, self.summary())

    def close(self, status: str) -> dict[str, Any]:
        """Write what is left and the final sidecar.  After a disk error (here or earlier,
        recorded with :meth:`fail`): keep what is on disk, and say so in ``status``."""
        self.status = status
        try:
            final = self.summary()
            final["samples_written"] = self.writer.written + len(self.writer.rows)
            final["rows_in_memory_now"] = 0
            self.flush()
            self.writer.close(final)
        except DiskError as exc:
            self.fail(exc)
            self.lost_rows = len(self.writer.rows)
            self.writer.rows = []
            try:
                self.writer.close(self.summary())
            except DiskError:
                pass
        finally:
            self.events.close()
            if self._conflict_file is not None:
                self._conflict_file.close()
        if self.disk_error:
            self.status = (f"write failed ({self.disk_error}); {self.writer.written} rows on disk"
                           + (f", {self.lost_rows} in memory lost" if self.lost_rows else ""))
        try:
            self.write_meta()
        except DiskError:
            self.status += "; the sidecar is the last one written before the failure"
        return self.summary()

    def discard(self) -> None:
        """Remove the files of a closed recording that holds nothing (a start that failed)."""
        if self.writer.written or self.state_samples:
            return
        import shutil
        shutil.rmtree(self.out, ignore_errors=True) if self.out.is_dir() else self.out.unlink(missing_ok=True)
        for path in sidecar_paths(self.out).values():
            path.unlink(missing_ok=True)

    def fail(self, exc: DiskError) -> None:
        """A write failed: the recording stops (the caller's loop checks ``disk_error``)."""
        if self.disk_error is None:
            self.disk_error = str(exc)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None
