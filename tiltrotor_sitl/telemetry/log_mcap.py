"""The logger's MCAP file: the live view's channels (``foxglove_channels``), written by the
Foxglove SDK's MCAP writer (zstd chunks, message indexes, a summary with chunk indexes and
statistics at close).

Each flush ends the open chunk (``MCAPWriter.flush``), so a hard kill loses only the rows
buffered since the last flush, as for CSV and Parquet: a file without its summary (a
SIGKILL) still reads, chunk by chunk, with a streaming reader (``mcap.reader.
make_reader`` falls back to it; ``analysis.logs`` reads it that way).  ``--resume`` of an
MCAP log is refused: an MCAP file cannot be appended to after its footer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import CliError
from .foxglove_channels import VehicleChannels

MCAP_PROFILE = ""  # no ROS profile: Foxglove's own schemas
#: the uncompressed size of a chunk before the SDK starts a new one (a flush ends one sooner)
CHUNK_BYTES = 1 << 20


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
        dropped = 0
        for row in self.rows:
            try:
                self.channels.row(row)
                self.written += 1
            except Exception:  # a row the SDK cannot encode: counted, never the end of a recording
                dropped += 1
        for event in self.events:
            try:
                self.channels.event(event)
            except Exception:
                pass
        self.rows, self.events = [], []
        self._writer.flush()
        return dropped

    def close(self, metadata: dict[str, Any]) -> None:
        try:
            self.flush()
            import json
            self._writer.write_metadata("tiltrotor.log_summary", {"json": json.dumps(metadata)})
        finally:
            self._writer.close()
            self.channels.close()
