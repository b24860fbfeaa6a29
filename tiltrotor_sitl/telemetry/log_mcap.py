"""The one MCAP writer (``log --out X.mcap``, and the state tables of ``simulate --mcap`` and
``sweep --mcap`` through :func:`write_table_mcap`): the live view's channels
(``foxglove_channels``), written by the Foxglove SDK's MCAP writer (zstd chunks, message indexes, a summary with chunk indexes and
statistics at close).

Each flush ends the open chunk (``MCAPWriter.flush``), so a hard kill loses only the rows
buffered since the last flush, as for CSV and Parquet: a file without its summary (a
SIGKILL) still reads, chunk by chunk, with a streaming reader (``mcap.reader.
make_reader`` falls back to it; ``analysis.logs`` reads it that way).  ``--resume`` of an
MCAP log is refused: an MCAP file cannot be appended to after its footer.

A full disk (ENOSPC, or EFBIG past a file-size limit) stops the recording as it does for CSV
and Parquet: the SDK's failed write is raised as :class:`~.log_writers.DiskError` with the OS's
reason, the logger prints its one stop line and exits 1.  What a reader sees then: the file has
no summary (the SDK cannot write one after a failed write), and the streaming reader reads every
chunk up to the last complete one, which holds every row of the flushes before the failing one
(``written`` counts those); the torn chunk after it is skipped (``analysis.logs`` says so in a
note).  The SDK reports each message it then cannot write as a warning on its Python logger
(``foxglove.log_sink_set``): :class:`_WriteFailures` keeps the first (for the reason) and drops
the rest, so the failure is one line, not one per message.
"""

from __future__ import annotations

import errno
import logging
import os
import re
import resource
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import CliError
from .foxglove_channels import VehicleChannels
from .log_writers import DiskError

MCAP_PROFILE = ""  # no ROS profile: Foxglove's own schemas
#: the uncompressed size of a chunk before the SDK starts a new one (a flush ends one sooner)
CHUNK_BYTES = 1 << 20
#: the SDK's Python logger on which it reports a message it could not write
SDK_LOGGER = "foxglove.log_sink_set"


class _WriteFailures(logging.Filter):
    """Counts the SDK's "error logging message: McapError(Io(Os { code: N ...}))" warnings and
    keeps them off the output (the writer raises one DiskError instead)."""

    def __init__(self) -> None:
        super().__init__()
        self.first: str | None = None
        self.count = 0

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if "error logging message" not in text:
            return True
        self.count += 1
        self.first = self.first or text
        return False

    def os_error(self, sdk_text: str, path: Path) -> OSError:
        """The OS error behind a failed write.  The errno the SDK reported when it logged one;
        else, as its exception carries no errno, what the OS shows: EFBIG when the file is
        within a chunk of the process's RLIMIT_FSIZE, ENOSPC when its file system has less room
        than one chunk; else the SDK's own text."""
        found = re.search(r"code: (\d+)", self.first or "")
        if found:
            code = int(found.group(1))
            return OSError(code, os.strerror(code))
        try:
            soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
            if soft != resource.RLIM_INFINITY and path.stat().st_size + CHUNK_BYTES >= soft:
                return OSError(errno.EFBIG, os.strerror(errno.EFBIG))
            st = os.statvfs(path.parent)
            if st.f_bavail * st.f_frsize < CHUNK_BYTES:
                return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        except OSError:
            pass
        return OSError(errno.EIO, sdk_text)


class McapWriter:
    """The ColumnarWriter interface (append, flush, close, counters) over an MCAP file."""

    fmt = "mcap"

    def __init__(self, path: Path, *, resume: bool = False):
        if resume and path.exists():
            raise CliError(f"--resume {path}: an MCAP log cannot be resumed (write a new file)")
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions
        self.path = path
        self.rows: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.written = self.rows_before = self.torn_bytes_cut = self.max_buffered = 0
        self.compacted = False
        self.failed: DiskError | None = None
        self._failures = _WriteFailures()
        logging.getLogger(SDK_LOGGER).addFilter(self._failures)
        self._context = foxglove.Context()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = foxglove.open_mcap(
                str(path), context=self._context,
                writer_options=MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=CHUNK_BYTES,
                                                compression_threads=0))
        except OSError as exc:
            raise CliError(f"cannot write {path}: {exc.strerror or exc}") from None
        except Exception as exc:  # the SDK's own error type for an existing file
            raise CliError(f"cannot write {path}: {exc}") from None
        self.channels = VehicleChannels(self._context)

    def append(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        self.max_buffered = max(self.max_buffered, len(self.rows))

    def add_event(self, event: dict[str, Any]) -> None:
        self.events.append(event)

    def flush(self) -> int:
        """Write the buffered rows and events and end the chunk; returns rows dropped as unwritable."""
        if self.failed is not None:
            raise self.failed
        dropped = pending = 0
        for row in self.rows:
            try:
                self.channels.row(row)
                pending += 1
            except Exception:  # a row the SDK cannot encode: counted, never the end of a recording
                dropped += 1
        for event in self.events:
            try:
                self.channels.event(event)
            except Exception:
                pass
        self.rows, self.events = [], []
        self._sdk(self._writer.flush)
        self.written += pending
        return dropped

    def _sdk(self, call, *args) -> None:
        """One SDK write; its failure (a RuntimeError, or a write it reported on its logger) is a
        DiskError, and stays one: the SDK refuses every write after a failed one."""
        if self.failed is not None:
            raise self.failed
        try:
            call(*args)
        except RuntimeError as exc:
            self.failed = DiskError(self.path, self._failures.os_error(str(exc), self.path))
        if self.failed is None and self._failures.count:
            self.failed = DiskError(self.path, self._failures.os_error("", self.path))
        if self.failed is not None:
            raise self.failed

    def close(self, metadata: dict[str, Any]) -> None:
        try:
            self.flush()
            import json
            self._sdk(self._writer.write_metadata, "tiltrotor.log_summary", {"json": json.dumps(metadata)})
        finally:
            try:
                self._writer.close()  # the summary; after a failed write the SDK writes nothing more
            except RuntimeError:
                pass
            self.channels.close()
            logging.getLogger(SDK_LOGGER).removeFilter(self._failures)


#: rows of a state table written between two flushes (each ends a chunk) by :func:`write_table_mcap`
TABLE_ROWS_PER_FLUSH = 10_000


def write_table_mcap(path: Path, columns: Mapping[str, np.ndarray], *, source: str, sysid: int = 1) -> None:
    """A state table (``layout.LOG_COLUMNS`` by name, as ``simulate`` and ``sweep`` hold it) as an
    MCAP log with the logger's channels: one row per table row, ``t_us`` from ``t_s``, ``seq``
    its index (a headless run has no mode: those columns are null).  DiskError if a write fails."""
    writer = McapWriter(path)
    names = list(columns)
    t_s = columns["t_s"]
    try:
        for i in range(len(t_s)):
            row = {n: float(columns[n][i]) for n in names}
            row.update(t_us=int(round(t_s[i] * 1e6)), seq=i, sysid=sysid)
            writer.append(row)
            if len(writer.rows) >= TABLE_ROWS_PER_FLUSH:
                writer.flush()
    finally:  # the summary; after a failed write close() raises the same DiskError again
        writer.close({"source": source, "rows": len(t_s)})
