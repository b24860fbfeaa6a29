"""The logger's files: the table (Parquet part directory or CSV), and the atomic sidecar.

Rows are kept in memory and written at every flush, so a hard kill loses only what was
buffered since the last one (the sidecar says how much that can be).

* CSV: whole lines appended with unbuffered writes; the file size after the last complete
  flush is remembered, and a failed write (ENOSPC, EFBIG, EIO) truncates the file back to
  it, so the file always ends with a complete record.
* Parquet keeps its index in a footer written at close, so one growing file would be
  unreadable after a SIGKILL.  While recording, the ``.parquet`` path is a *directory* of
  complete part files, one per flush (each written under a dot-name and renamed, so a reader
  never sees half a part; pyarrow, pandas, polars and DuckDB skip dot-files and read the
  directory as one table).  ``close`` compacts the parts into one ``.parquet`` file (written
  aside, then swapped in); if that fails (a full disk) the directory stays, readable.

**Resume** (``log --resume``): an existing CSV log with the same header gets new lines
appended (a torn last line, left by a kill or a full disk, is cut off first); an existing
Parquet log of the same schema, a part directory or a compacted file, gets new part files
after its own.  Anything else at the path is refused.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

from ..errors import CliError
from .log_schema import CSV_HEADER, LOG_COLUMN_NAMES, LOG_COLUMNS_TYPED, LOG_SCHEMA

_PART = re.compile(r"^part-(\d{6,})\.parquet$")


class DiskError(Exception):
    """A write to the log failed (ENOSPC, EFBIG, EIO...): the recording cannot go on."""

    def __init__(self, path: Path, exc: OSError):
        super().__init__(f"{path}: {exc.strerror or exc}")
        self.path, self.errno = path, exc.errno


def atomic_write_json(path: Path, obj: Any) -> None:
    """Whole or not at all: a reader (or a kill) never sees half a sidecar."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise DiskError(path, exc) from None


class AppendFile:
    """An append-only file of whole records (lines): unbuffered writes, and a failed write
    truncates the file back to the end of the last complete one before raising DiskError.
    ``resume`` keeps the existing content, cutting a torn last line (no newline) first."""

    def __init__(self, path: Path, *, resume: bool = False):
        self.path = path
        self.torn_bytes_cut = 0
        self.lines_before = 0
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | (0 if resume else os.O_EXCL), 0o644)
        self._good_size = 0
        if resume:
            with open(path, "rb") as f:
                data = f.read()
            end = data.rfind(b"\n") + 1
            self.torn_bytes_cut = len(data) - end
            self.lines_before = data.count(b"\n", 0, end)
            os.ftruncate(self._fd, end)
            self._good_size = end
            os.lseek(self._fd, end, os.SEEK_SET)

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self._fd, view):]
        except OSError as exc:
            try:
                os.ftruncate(self._fd, self._good_size)  # frees space: works on a full disk
                os.lseek(self._fd, self._good_size, os.SEEK_SET)
            except OSError:
                pass
            raise DiskError(self.path, exc) from None
        self._good_size += len(data)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _pyarrow():
    import pyarrow as pa
    import pyarrow.parquet as pq
    types = {"int64": pa.int64(), "int32": pa.int32(), "float64": pa.float64(), "string": pa.string(),
             "bool": pa.bool_()}
    schema = pa.schema([(n, types[t]) for n, t in LOG_COLUMNS_TYPED], metadata={"tiltrotor.schema": LOG_SCHEMA})
    return pa, pq, schema


def check_resumable(path: Path, fmt: str) -> str:
    """Why ``path`` cannot be resumed as a ``fmt`` log of this schema, or "" if it can."""
    if fmt == "mcap":
        return "is an MCAP file, which cannot be appended to after its summary (write a new file)"
    if fmt == "csv":
        if not path.is_file():
            return "is not a regular file"
        with open(path, "rb") as f:
            first = f.readline(len(CSV_HEADER) + 2)
        if first.rstrip(b"\r\n").decode("utf-8", "replace") != CSV_HEADER:
            return "is not a tiltrotor CSV log of this schema (its header differs)"
        return ""
    _, pq, schema = _pyarrow()
    if path.is_dir():
        files = [p for p in path.iterdir() if not p.name.startswith(".")]
        if any(not _PART.match(p.name) for p in files):
            return "is a directory holding other files than a log's part-NNNNNN.parquet"
    elif path.is_file():
        files = [path]
    else:
        return "is neither a file nor a directory"
    for f in files:
        try:
            s = pq.read_schema(str(f))
        except Exception:
            return f"holds {f.name}, which is not a readable Parquet file"
        if not s.equals(schema, check_metadata=False) or (s.metadata or {}).get(b"tiltrotor.schema") != LOG_SCHEMA.encode():
            return f"holds {f.name}, which is not a tiltrotor log of schema {LOG_SCHEMA}"
    return ""


class ColumnarWriter:
    """See the module docstring.  Every OSError of a write is raised as :class:`DiskError`."""

    def __init__(self, path: Path, fmt: str, *, resume: bool = False):
        self.path, self.fmt = path, fmt
        self.rows: list[dict[str, Any]] = []
        self.written = 0          # rows written by this run
        self.rows_before = 0      # rows the resumed log already held
        self.torn_bytes_cut = 0   # a torn last CSV line removed when resuming
        self.max_buffered = 0
        self.parts = 0
        self.compacted = False
        self._file: AppendFile | None = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            if fmt == "parquet":
                self._open_parquet(resume and path.exists())
            else:
                self._open_csv(resume and path.exists())
        except OSError as exc:
            raise CliError(f"cannot write {path}: {exc.strerror or exc}") from None

    # -------------------------------------------------------------- opening
    def _open_parquet(self, resume: bool) -> None:
        self._pa, self._pq, self._schema = _pyarrow()
        if resume and self.path.is_file():  # a compacted log: becomes part 0 of a directory again
            aside = self.path.with_name(f".{self.path.name}.resume")
            aside.mkdir()
            os.rename(self.path, aside / "part-000000.parquet")
            os.rename(aside, self.path)
        if resume:
            for junk in self.path.glob(".*.tmp"):  # a part a kill interrupted
                junk.unlink()
            parts = [p for p in self.path.iterdir() if _PART.match(p.name)]
            self.parts = 1 + max((int(_PART.match(p.name)[1]) for p in parts), default=-1)
            self.rows_before = sum(self._pq.ParquetFile(str(p)).metadata.num_rows for p in parts)
        else:
            self.path.mkdir()
            self._write_part([])  # an empty but valid table from the start

    def _open_csv(self, resume: bool) -> None:
        self._file = AppendFile(self.path, resume=resume)
        if resume:
            self.torn_bytes_cut = self._file.torn_bytes_cut
            self.rows_before = max(0, self._file.lines_before - 1)
        else:
            self._file.write((CSV_HEADER + "\r\n").encode())

    # -------------------------------------------------------------- writing
    def _write_part(self, rows: list[dict[str, Any]]) -> None:
        arrays = [self._pa.array([r.get(name) for r in rows], type=self._schema.field(name).type)
                  for name in LOG_COLUMN_NAMES]
        table = self._pa.Table.from_arrays(arrays, schema=self._schema)
        name = f"part-{self.parts:06d}.parquet"
        tmp = self.path / f".{name}.tmp"
        try:
            self._pq.write_table(table, str(tmp), compression="zstd")
            os.replace(tmp, self.path / name)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise DiskError(self.path / name, exc) from None
        self.parts += 1

    def _csv_bytes(self, rows: list[dict[str, Any]]) -> bytes:
        buf = io.StringIO()
        w = csv.writer(buf)
        for r in rows:
            w.writerow(["" if r.get(n) is None else (repr(r[n]) if t == "float64" else r[n])
                        for n, t in LOG_COLUMNS_TYPED])
        return buf.getvalue().encode("utf-8")

    def _encode_or_split(self, rows: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], int]:
        """The rows that can be written, and how many could not (validated rows always can:
        this guard is why one odd row can never end a recording)."""
        try:
            (self._csv_bytes if self.fmt == "csv" else self._arrow_check)(rows)
            return rows, 0
        except Exception:
            ok = []
            for r in rows:
                try:
                    (self._csv_bytes if self.fmt == "csv" else self._arrow_check)([r])
                    ok.append(r)
                except Exception:
                    pass
            return ok, len(rows) - len(ok)

    def _arrow_check(self, rows: list[dict[str, Any]]) -> None:
        for name in LOG_COLUMN_NAMES:
            self._pa.array([r.get(name) for r in rows], type=self._schema.field(name).type)

    def append(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        if len(self.rows) > self.max_buffered:
            self.max_buffered = len(self.rows)

    def flush(self) -> int:
        """Write the buffered rows; returns how many were dropped as unwritable."""
        if not self.rows:
            return 0
        rows, dropped = self._encode_or_split(self.rows)
        if rows:
            if self.fmt == "parquet":
                self._write_part(rows)
            else:
                self._file.write(self._csv_bytes(rows))
        self.written += len(rows)
        self.rows = []
        return dropped

    def close(self, metadata: dict[str, Any]) -> None:
        """Flush (DiskError if that fails), then compact a Parquet directory if there is room."""
        try:
            self.flush()
        finally:
            if self._file is not None:
                self._file.close()
        if self.fmt == "parquet" and self.path.is_dir():
            self._compact(metadata)

    def _compact(self, metadata: dict[str, Any]) -> None:
        table = self._pq.read_table(str(self.path), schema=self._schema)
        meta = dict(self._schema.metadata or {})
        meta[b"tiltrotor.log_summary"] = json.dumps(metadata).encode()
        compact = self.path.with_name(f".{self.path.name}.compact")
        old = self.path.with_name(f".{self.path.name}.parts")
        try:
            self._pq.write_table(table.replace_schema_metadata(meta), str(compact), compression="zstd")
        except OSError:
            compact.unlink(missing_ok=True)  # no room for the copy: the directory stays, readable
            return
        # at every moment the path is the directory or the whole file
        shutil.rmtree(old, ignore_errors=True)  # left by a kill during an earlier close
        os.rename(self.path, old)
        os.replace(compact, self.path)
        shutil.rmtree(old, ignore_errors=True)
        self.compacted = True
