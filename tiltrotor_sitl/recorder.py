"""The run folder: a .tlog of every MAVLink frame sent and received, and the core's state table.

* ``flight.tlog``: MAVProxy's format, each frame prefixed by a 64-bit big-endian timestamp
  in microseconds since the Unix epoch.  The timestamp is *simulation* time
  (start-of-run wall epoch + t_sim), so spacing in the log is the vehicle's time at any
  ``--speedup`` and mavlogdump.py / MAVExplorer show real dates.  Every frame sent appears
  once per link it went out on (with that link's sequence number); received frames appear
  as received.
* ``state.csv``: the core's state table (kernel.LOG_COLUMNS, rows written by the core's
  own ``kernel.write_log_row``) every ``interval_us`` of simulation time.  Each row is the
  state at t with the controller diagnostics (reference, det ratio, ...) of the control step
  that ended at t.

Both are buffered and written out by :meth:`RunRecorder.flush` (the service calls it about
every 0.25 s of wall time) and at close, which the service reaches on Ctrl-C and SIGTERM,
so both files are complete after either.

A write that fails (disk full, the folder gone, an I/O error) never stops the vehicle: the
writer reports it once through ``on_error`` (the service turns it into a STATUSTEXT), keeps
what is already on disk, drops what it cannot write, and counts it (issue 5).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from . import kernel

_STAMP = struct.Struct(">Q")


class _Guarded:
    """Shared by the writers: the first OSError is reported; the file then stops growing."""

    path: Path
    on_error = staticmethod(lambda text: None)

    def _init_guard(self) -> None:
        self.error: str | None = None
        #: frames or rows that could not be written after the error
        self.dropped = 0

    def _fail(self, exc: OSError, pending: int) -> None:
        self.dropped += pending
        if self.error is None:
            self.error = f"{self.path}: {exc.strerror or exc}"
            self.on_error(f"Logging stopped: cannot write {self.error}; the vehicle keeps flying")

    def _close_file(self, f) -> None:
        try:
            f.flush()
            os.fsync(f.fileno())
        except OSError as exc:
            self._fail(exc, 0)
        finally:
            try:
                f.close()
            except OSError:
                pass


class TlogWriter(_Guarded):
    def __init__(self, path: Path, epoch_us: int):
        self.path = Path(path)
        self.epoch_us = epoch_us
        self._f = open(self.path, "wb")
        self._buf = bytearray()
        self._buffered = 0
        self.frames = 0
        self._init_guard()

    def write(self, t_us: int, frames: list[bytes]) -> None:
        if self.error is not None:
            self.dropped += len(frames)
            return
        self._buffered += len(frames)
        stamp = _STAMP.pack(self.epoch_us + t_us)
        buf = self._buf
        for f in frames:
            buf += stamp
            buf += f
        self.frames += len(frames)
        if len(buf) > 1 << 20:
            self.flush()

    def flush(self) -> None:
        if self.error is not None:
            return
        try:
            if self._buf:
                self._f.write(self._buf)
            self._f.flush()
        except OSError as exc:
            self.frames -= self._buffered
            self._fail(exc, self._buffered)
        self._buf.clear()
        self._buffered = 0

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            self._close_file(self._f)


class StateTableWriter(_Guarded):
    """CSV of the core's state table, written in blocks through pyarrow (fast, full precision)."""

    BLOCK = 4096

    def __init__(self, path: Path, interval_us: int):
        self.path = Path(path)
        self.interval_us = interval_us
        self.columns = kernel.LOG_COLUMNS
        self._buf = np.empty((self.BLOCK, kernel.N_LOG))
        self._n = 0
        self.rows = 0
        self.next_us = 0
        self._f = open(self.path, "wb")
        self._writer = pacsv.CSVWriter(self._f, pa.schema([(c, pa.float64()) for c in self.columns]))
        self._init_guard()

    def due(self, t_us: int) -> bool:
        return self.interval_us > 0 and t_us >= self.next_us

    def record(self, t_us: int, X: np.ndarray, D: np.ndarray) -> None:
        if self.error is not None:
            self.dropped += 1
            self.next_us = (t_us // self.interval_us + 1) * self.interval_us
            return
        kernel.write_log_row(self._buf[self._n], t_us * 1e-6, X, D)
        self._n += 1
        self.rows += 1
        self.next_us = (t_us // self.interval_us + 1) * self.interval_us
        if self._n == self.BLOCK:
            self.flush()

    def flush(self) -> None:
        if self.error is not None:
            return
        try:
            if self._n:
                cols = np.ascontiguousarray(self._buf[:self._n].T)  # contiguous columns: zero-copy arrays
                table = pa.Table.from_arrays([pa.array(cols[i]) for i in range(cols.shape[0])],
                                             names=list(self.columns))
                self._writer.write_table(table)
            self._f.flush()
        except OSError as exc:
            self.rows -= self._n
            self._fail(exc, self._n)
        self._n = 0

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            if self.error is None:
                try:
                    self._writer.close()
                except OSError as exc:
                    self._fail(exc, 0)
            self._close_file(self._f)


class RunRecorder:
    """The run folder's writers."""

    def __init__(self, folder: Path, epoch_us: int, state_interval_us: int):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.tlog = TlogWriter(self.folder / "flight.tlog", epoch_us)
        self.state = StateTableWriter(self.folder / "state.csv", state_interval_us) if state_interval_us > 0 else None

    def set_on_error(self, report) -> None:
        """``report(text)`` is called once per file that stops being written."""
        for w in (self.tlog, self.state):
            if w is not None:
                w.on_error = report

    @property
    def errors(self) -> list[str]:
        return [f"{w.error} ({w.dropped} {'frames' if w is self.tlog else 'rows'} not written)"
                for w in (self.tlog, self.state) if w is not None and w.error]

    def flush(self) -> None:
        self.tlog.flush()
        if self.state is not None:
            self.state.flush()

    def close(self) -> None:
        try:
            self.tlog.close()
        finally:
            if self.state is not None:
                self.state.close()
