"""The run folder: a .tlog of every MAVLink frame sent and received, and the core's state table.

* ``flight.tlog``: MAVProxy's format, each frame prefixed by a 64-bit big-endian timestamp
  in microseconds since the Unix epoch.  The timestamp is *simulation* time
  (start-of-run wall epoch + t_sim), so spacing in the log is the vehicle's time at any
  ``--speedup`` and mavlogdump.py / MAVExplorer show real dates.  Every frame sent appears
  once per link it went out on (with that link's sequence number); received frames appear
  as received.  **Rate floor** (README "Hardening report", class 8): a streamed telemetry message is
  recorded at most :data:`TLOG_MAX_HZ` per link (a token bucket, bursts of
  :data:`TLOG_BURST`, on a link while any of its streams runs faster than that), whatever
  rate a client requested; PX4's fastest default stream
  (ATTITUDE at 100 Hz on the API link) is never thinned.  As PX4's ulog and ArduPilot's
  dataflash log record at the logger's own rates, not the GCS's.  Received frames, replies
  and STATUSTEXT are recorded in full (the operator messages are rate-limited at their
  source, :mod:`tiltrotor_sitl.service.textlimit`).
* ``state.csv``: the core's state table (layout.LOG_COLUMNS: the table row of the
  :class:`~tiltrotor_sitl.core.snapshot.Snapshot`, which the core's own ``kernel.write_log_row``
  wrote) every ``interval_us`` of simulation time.  Each row is the state at t with the
  controller diagnostics (reference, det ratio, ...) of the control step that ended at t.
  The recorder is a :class:`~tiltrotor_sitl.service.sinks.TelemetrySink` like the others:
  it sees the snapshots the loop hands every sink, never the Simulation.

Both are buffered and written out by :meth:`RunRecorder.flush` (the service calls it about
every 0.25 s of wall time) and at close, which the service reaches on Ctrl-C, SIGTERM,
SIGHUP and SIGQUIT, so both files are complete after any of them.

**Whole records or nothing.**  A block is written with ``os.write`` on the raw descriptor;
if a write fails (disk full, a file size limit, the folder gone, an I/O error), the file is
cut back (``ftruncate``) to the end of the last block written whole, so the tlog ends on a
whole frame and the state table on a whole line (README "Hardening report", class 7).  The writer then
reports it once through ``on_error`` (the service turns it into a STATUSTEXT), keeps what
is on disk, drops what it cannot write and counts it; the vehicle flies on.

**Size cap** (``run --max-log-mb``, default :data:`DEFAULT_MAX_LOG_MB`): the tlog and the
state table together never exceed it.  The first block that would cross it stops both
files at their last whole block, reported once, as PX4's logger stops and says so when
its disk limit is reached.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from ..core import layout
from ..core.snapshot import Snapshot
from ..service.sinks import VehicleStatus
from . import state_table

_STAMP = struct.Struct(">Q")
#: run --max-log-mb default: about 5.5 h of a default run (README, resource bounds)
DEFAULT_MAX_LOG_MB = 1024
#: the tlog's rate ceiling per streamed message per link (Hz of simulation time), and burst
TLOG_MAX_HZ = 100.0
TLOG_BURST = 5.0
_FLOOR_INTERVAL_US = int(round(1e6 / TLOG_MAX_HZ))


class LogBudget:
    """The bytes the run folder may still take; shared by its writers."""

    def __init__(self, max_bytes: int):
        self.max_bytes = int(max_bytes)
        self.used = 0
        self.full = False

    def admit(self, n: int) -> bool:
        if not self.full and self.used + n > self.max_bytes:
            self.full = True
        return not self.full


class _Writer:
    """A file written in whole blocks (module doc): the first failure is reported; the file
    then stops growing."""

    on_error = staticmethod(lambda text: None)
    #: what one record is, for the reports
    unit = "records"

    def __init__(self, path: Path, budget: LogBudget):
        self.path = Path(path)
        self.budget = budget
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.size = 0  # bytes on disk, all whole records
        self.error: str | None = None
        #: records that could not be written (after an error or the size cap)
        self.dropped = 0
        #: records of the last block that fitted under the cap (the rest of it was dropped)
        self.written_at_cap = 0

    @property
    def stopped(self) -> bool:
        return self.error is not None or self.budget.full

    def _fail(self, exc: OSError, pending: int) -> None:
        self.dropped += pending
        if self.error is None:
            self.error = f"{self.path}: {exc.strerror or exc}"
            self.on_error(f"Logging stopped: cannot write {self.error}; the vehicle keeps flying")

    def _whole_prefix(self, data: bytes, room: int) -> tuple[int, int]:
        """(bytes, records) of the whole records at the start of ``data`` that fit in ``room``."""
        raise NotImplementedError

    def _write(self, data: bytes, records: int) -> bool:
        """Write ``data`` whole, or cut the file back to where it was; False if not all written.
        At the size cap, the whole records that still fit are written, then the file stops."""
        if self.stopped:
            self.dropped += records
            return False
        if not self.budget.admit(len(data)):
            n_bytes, n_records = self._whole_prefix(data, self.budget.max_bytes - self.budget.used)
            self.dropped += records - n_records
            if n_bytes and self._put(data[:n_bytes], n_records):
                self.written_at_cap = n_records
            return False
        return self._put(data, records)

    def _put(self, data: bytes, records: int, reserved: int = 0) -> bool:
        """Write ``data`` whole or not at all (module doc); ``reserved`` bytes of it were counted already."""
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self._fd, view):]
        except OSError as exc:
            try:  # a short write left part of a record: cut back to the last whole one
                os.ftruncate(self._fd, self.size)
                os.lseek(self._fd, self.size, os.SEEK_SET)
            except OSError:
                pass  # /dev/full and pipes cannot be truncated; nothing of this block reached them
            self._fail(exc, records)
            return False
        self.size += len(data)
        self.budget.used += len(data) - reserved
        return True

    def _close_fd(self) -> None:
        if self._fd < 0:
            return
        try:
            os.fsync(self._fd)
        except OSError as exc:
            if self.size:  # a device without fsync (/dev/full, a pipe) is not an error
                self._fail(exc, 0)
        finally:
            os.close(self._fd)
            self._fd = -1


class TlogWriter(_Writer):
    unit = "frames"

    def __init__(self, path: Path, epoch_us: int, budget: LogBudget | None = None):
        super().__init__(path, budget or LogBudget(DEFAULT_MAX_LOG_MB << 20))
        self.epoch_us = epoch_us
        self._buf = bytearray()
        self._buffered = 0
        self.frames = 0
        #: message ids the rate floor applies to (the endpoint's streamable telemetry)
        self.thin_ids: frozenset[int] = frozenset()
        self._buckets: dict[tuple[object, int], list[float]] = {}
        #: sent frames left out by the rate floor
        self.thinned = 0

    def _keep(self, t_us: int, link: object, frame: bytes) -> bool:
        """The rate floor (module doc): one token per frame, TLOG_MAX_HZ per (link, msgid)."""
        msgid = (frame[7] | frame[8] << 8 | frame[9] << 16) if frame[0] == 0xFD else frame[5]
        if msgid not in self.thin_ids:
            return True
        b = self._buckets.get((link, msgid))
        if b is None:
            b = self._buckets[(link, msgid)] = [TLOG_BURST, t_us]
        elif t_us > b[1]:
            b[0] = min(TLOG_BURST, b[0] + (t_us - b[1]) * 1e-6 * TLOG_MAX_HZ)
            b[1] = t_us
        if b[0] >= 1.0:
            b[0] -= 1.0
            return True
        self.thinned += 1
        return False

    def write(self, t_us: int, frames: list[bytes], link: object = None) -> None:
        """Record ``frames`` at ``t_us``.  Sent frames name their ``link`` (the endpoint's
        LinkState): while one of that link's streams runs faster than the floor, its
        streamable messages pass the rate floor (a link within it costs nothing here)."""
        if self.stopped:
            self.dropped += len(frames)
            return
        if link is not None and self.thin_ids:
            schedule = getattr(link, "schedule", None)
            if schedule is None or schedule.min_interval_us() < _FLOOR_INTERVAL_US:
                frames = [f for f in frames if len(f) > 9 and self._keep(t_us, link, f)]
        if not frames:
            return
        self._buffered += len(frames)
        stamp = _STAMP.pack(self.epoch_us + t_us)
        buf = self._buf
        buf += stamp  # every frame after its stamp: stamp f1 stamp f2 ... in one join
        buf += stamp.join(frames)
        self.frames += len(frames)
        if len(buf) > 1 << 20:
            self.flush()

    def _whole_prefix(self, data: bytes, room: int) -> tuple[int, int]:
        """Walk the stamped frames (8-byte stamp, then a MAVLink 1 or 2 frame, signed or not)."""
        pos = n = 0
        while pos + 10 <= len(data):
            magic, length = data[pos + 8], data[pos + 9]
            if magic == 0xFD:
                size = 12 + length + (13 if data[pos + 10] & 0x01 else 0)  # incompat flags: signed
            else:
                size = 8 + length
            if pos + 8 + size > room:
                break
            pos += 8 + size
            n += 1
        return pos, n

    def flush(self) -> None:
        if self._buf and not self._write(bytes(self._buf), self._buffered):
            self.frames -= self._buffered - self.written_at_cap
            self.written_at_cap = 0
        self._buf.clear()
        self._buffered = 0

    def close(self) -> None:
        if self._fd >= 0:
            self.flush()
            self._close_fd()


class StateTableWriter(_Writer):
    """CSV of the core's state table, encoded in blocks by pyarrow (fast, full precision)."""

    BLOCK = 4096
    unit = "rows"

    def __init__(self, path: Path, interval_us: int, budget: LogBudget | None = None):
        super().__init__(path, budget or LogBudget(DEFAULT_MAX_LOG_MB << 20))
        self.interval_us = interval_us
        self.columns = layout.LOG_COLUMNS
        self._schema = state_table.schema(self.columns)
        self._buf = np.empty((self.BLOCK, layout.N_LOG))
        self._n = 0
        self.rows = 0
        self.next_us = 0
        #: written with the first block (so a failure is reported through on_error, set later)
        self._header = self._encode(self._schema.empty_table(), pacsv.WriteOptions(include_header=True))
        self._header_in_block = False
        self.budget.used += len(self._header)  # reserved: the table always gets its header, cap or not

    @staticmethod
    def _encode(table: pa.Table, options) -> bytes:
        sink = pa.BufferOutputStream()
        pacsv.write_csv(table, sink, write_options=options)
        return sink.getvalue().to_pybytes()

    def _whole_prefix(self, data: bytes, room: int) -> tuple[int, int]:
        """Whole lines (the header counts as none) that fit in ``room``."""
        cut = data.rfind(b"\n", 0, max(0, room)) + 1
        return cut, max(0, data.count(b"\n", 0, cut) - (1 if self._header_in_block else 0))

    def due(self, t_us: int) -> bool:
        return self.interval_us > 0 and t_us >= self.next_us

    def record(self, snapshot: Snapshot) -> None:
        self.next_us = (snapshot.t_us // self.interval_us + 1) * self.interval_us
        if self.stopped:
            self.dropped += 1
            return
        self._buf[self._n] = snapshot.table_row
        self._n += 1
        self.rows += 1
        if self._n == self.BLOCK:
            self.flush()

    def flush(self, header_only: bool = False) -> None:
        if self._header and self.error is None and self.budget.full:  # the tlog reached the cap first
            self._put(self._header, 0, reserved=len(self._header))
            self._header = b""
        if not self._n and not (header_only and self._header):
            return
        table = state_table.arrow_table(state_table.contiguous_columns(self._buf[:self._n]), self.columns)
        data = state_table.csv_rows(table) if self._n else b""
        header, self._header = self._header, b""
        self._header_in_block = bool(header)
        self.budget.used -= len(header)  # no longer reserved: this block carries it
        if not self._write(header + data, self._n):
            self.rows -= self._n - max(0, self.written_at_cap)
            self.written_at_cap = 0
        self._n = 0

    def close(self) -> None:
        if self._fd >= 0:
            self.flush(header_only=True)
            self._close_fd()


#: the state table is written on every STATE_FLUSH_EVERY-th flush of the run folder (the
#: service flushes every 0.25 s of wall time, so once a wall second): encoding a block costs
#: about 0.6 ms whatever its length up to ~50 rows, and four encodes a second were a seventh
#: of the service's CPU at --speedup 1.  The first flush writes it (its header lands early, as
#: before, should the disk fill up later), the tlog is still written at every flush, and both
#: at exit; a kill -9 loses at most a wall second of state rows.
STATE_FLUSH_EVERY = 4


class RunRecorder:
    """The run folder's writers, under one size cap."""

    def __init__(self, folder: Path, epoch_us: int, state_interval_us: int, max_log_mb: float = DEFAULT_MAX_LOG_MB):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.max_log_mb = max_log_mb
        self.budget = LogBudget(int(max_log_mb * (1 << 20)))
        self.tlog = TlogWriter(self.folder / "flight.tlog", epoch_us, self.budget)
        self.state = (StateTableWriter(self.folder / "state.csv", state_interval_us, self.budget)
                      if state_interval_us > 0 else None)
        self._report = lambda text: None
        self._cap_reported = False
        self._flushes = 0

    # the sink contract (service/sinks.py): the state table is due in simulation time
    def publish(self, snapshot: Snapshot, status: VehicleStatus) -> None:
        if self.state is not None and self.state.due(snapshot.t_us):
            self.state.record(snapshot)

    def status_text(self, t_us: int, severity: int, text: str) -> None:
        """Nothing to do: the tlog holds each STATUSTEXT as the endpoint sent it."""

    @property
    def writers(self) -> list[_Writer]:
        return [w for w in (self.tlog, self.state) if w is not None]

    def set_on_error(self, report) -> None:
        """``report(text)`` is called once per file that stops being written, and once at the cap."""
        self._report = report
        for w in self.writers:
            w.on_error = report

    def _cap_text(self) -> str:
        sizes = ", ".join(f"{w.path.name} {w.size / (1 << 20):.1f} MB" for w in self.writers)
        return f"the run folder reached --max-log-mb {self.max_log_mb:g} MB ({sizes})"

    def _check_cap(self) -> None:
        if self.budget.full and not self._cap_reported:
            self._cap_reported = True
            self._report(f"Logging stopped: {self._cap_text()}; the vehicle keeps flying")

    @property
    def errors(self) -> list[str]:
        out = [f"{w.error} ({w.dropped} {w.unit} not written)" for w in self.writers if w.error]
        if self.budget.full:
            lost = ", ".join(f"{w.dropped} {w.unit}" for w in self.writers if not w.error)
            out.append(f"{self._cap_text()}; not written: {lost}")
        return out

    def flush(self) -> None:
        """Write what is buffered: the tlog every call, the state table every
        ``STATE_FLUSH_EVERY`` calls (README "Logs")."""
        self._flushes += 1
        self.tlog.flush()
        if self.state is not None and self._flushes % STATE_FLUSH_EVERY == 1 % STATE_FLUSH_EVERY:
            self.state.flush()
        self._check_cap()

    def close(self) -> None:
        try:
            self.tlog.close()
        finally:
            if self.state is not None:
                self.state.close()
        self._check_cap()
