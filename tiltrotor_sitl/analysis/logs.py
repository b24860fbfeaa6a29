"""``tiltrotor-sitl analyze LOG``: plots and ``summary.json`` of a logged flight.

LOG is a Parquet, CSV or MCAP table with the core's state-table column names: a log written by
``tiltrotor-sitl log`` (also while it records, or after a kill or a full disk: then a Parquet
log is a directory of part files), the state table of ``tiltrotor-sitl simulate``, or a run
folder of ``run --out``/``simulate`` (its ``state.parquet`` or ``state.csv``).  A CSV's torn
last line (a write cut by a kill or a full disk) is skipped with a note, as is any row with
the wrong number of fields, rather than refusing the whole table.  The plots are the
core's own (``figures.plot_tracking_figures``: trajectory against reference, error over
time, rotor speeds, tilts, decoupling margin, per-lap RMS) and the numbers come from
``metrics.tracking_summary``, so a logged SITL flight compares directly with the headless
simulation's paper figures.  An MCAP log (``log --out X.mcap``) is read from its state
channels (JSON, schema ``tiltrotor.log/1``: the same columns); one that a kill left without
its summary is read chunk by chunk up to the last complete one, with a note.

Which stretch is analysed (``--window``):

* ``auto`` (default): if the log has a ``mode`` column, the longest stretch in OFFBOARD
  (a scripted mission's flight), else the whole log; within it, time 0 is the first row
  where the reference moves (a circle starts there, so laps are counted from there);
* ``all``: every row, time as logged;
* ``T0:T1``: the rows with T0 <= t_s <= T1 (seconds as logged; either side may be empty).

The lap length is ``--lap-s``, or, for a circular reference, 2 pi / omega with omega fitted
to the reference's angle about its centre.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import CliError


# ------------------------------------------------------------------ reading
def find_table(path: Path) -> Path:
    """The table a LOG argument names: a Parquet or CSV file; a Parquet *directory* of part
    files (what ``log`` leaves while recording, after a SIGKILL or on a full disk); or a run
    folder of ``run``/``simulate`` holding ``state.parquet`` or ``state.csv``."""
    if path.is_file():
        return path
    if not path.is_dir():
        raise CliError(f"{path}: no such file or folder")
    if path.suffix.lower() == ".parquet" or any(path.glob("part-*.parquet")):
        return path
    for name in ("state.parquet", "state.csv"):
        if (path / name).is_file():
            return path / name
    raise CliError(f"{path}: a folder without a log (expected Parquet part files, state.parquet or state.csv)")


def _read_csv(path: Path, notes: list[str]):
    """A CSV table, tolerating what a kill or a full disk leaves: a torn last line (no newline)
    is skipped with a note, and so is any row with the wrong number of fields."""
    import io

    import pyarrow.csv as pcsv
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data) and end > 0:
        notes.append(f"skipped a torn last line ({len(data) - end} bytes without a newline)")
        data = data[:end]
    bad: list[int] = []

    def skip(row) -> str:
        bad.append(row.number if row.number is not None else -1)
        return "skip"

    table = pcsv.read_csv(io.BytesIO(data), parse_options=pcsv.ParseOptions(invalid_row_handler=skip))
    if bad:
        notes.append(f"skipped {len(bad)} row(s) with the wrong number of fields (first at line {bad[0]})")
    return table


#: the state channels of an MCAP log carry this schema name (``telemetry.log_schema.LOG_SCHEMA``
#: is a version of it; analysis sits below telemetry, so a unit test holds the two together)
MCAP_STATE_SCHEMA_PREFIX = "tiltrotor.log/"


def _read_mcap(path: Path, notes: list[str]):
    """The rows of an MCAP log's state channels, in file order.  Read as a stream, so a file
    that a kill cut (no summary, a torn last chunk) yields every complete chunk."""

    import struct

    import pyarrow as pa
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader
    rows: list[dict[str, Any]] = []
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if (channel.message_encoding == "json" and schema is not None
                        and schema.name.startswith(MCAP_STATE_SCHEMA_PREFIX)):
                    rows.append(json.loads(message.data))
        # EndOfFile is an McapError; a file cut inside a record's fixed fields (a MessageIndex
        # after the last chunk, seen on a full disk) ends in the reader's struct.unpack
        except (McapError, EOFError, ValueError, struct.error) as exc:
            notes.append(f"read {len(rows)} rows up to the last complete chunk (the file ends without its "
                         f"summary: {type(exc).__name__})")
    if not rows:
        raise CliError(f"{path}: an MCAP file without {MCAP_STATE_SCHEMA_PREFIX}* state messages")
    table = pa.Table.from_pylist(rows)
    # a column no row filled (a headless run has no mode; a MAVLink source no tilts before its
    # first ACTUATOR_OUTPUT_STATUS) is left out, as a Parquet table of that source would be
    return table.select([n for n in table.column_names if table.column(n).null_count < len(table)])


def read_log(path: Path, notes: list[str] | None = None) -> dict[str, np.ndarray]:
    """A log (see :func:`find_table`) as ``{column: array}`` (strings stay object arrays);
    what had to be skipped to read it is appended to ``notes``."""
    notes = [] if notes is None else notes
    table_path = find_table(path)
    is_csv = table_path.is_file() and table_path.suffix.lower() == ".csv"
    is_mcap = table_path.is_file() and table_path.suffix.lower() == ".mcap"
    try:
        if is_csv:
            table = _read_csv(table_path, notes)
        elif is_mcap:
            table = _read_mcap(table_path, notes)
        else:
            import pyarrow.parquet as pq
            table = pq.read_table(str(table_path))
    except Exception as exc:  # pyarrow.ArrowInvalid and friends
        if isinstance(exc, CliError):
            raise
        raise CliError(f"{table_path}: not a readable {'CSV' if is_csv else 'MCAP' if is_mcap else 'Parquet'} table: "
                       f"{' '.join(str(exc).split())}") from None
    cols: dict[str, np.ndarray] = {}
    for name in table.column_names:
        col = table.column(name)
        try:
            cols[name] = col.to_numpy()
        except Exception:
            cols[name] = np.asarray(col.to_pylist(), dtype=object)
        if cols[name].dtype.kind in "iub" and name not in ("t_us", "seq", "sysid", "armed"):
            cols[name] = cols[name].astype(float)
    if "t_s" not in cols and "t_us" in cols:
        cols["t_s"] = cols["t_us"].astype(float) * 1e-6
    if "t_s" not in cols:
        raise CliError(f"{table_path}: no time column (t_s or t_us)")
    return cols


def read_sidecar(path: Path) -> dict[str, Any] | None:
    meta = path.with_name(path.name + ".meta.json")
    if not meta.is_file():
        return None
    try:
        return json.loads(meta.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


# ------------------------------------------------------------------ windows and laps
def _longest_run(mask: np.ndarray) -> tuple[int, int] | None:
    """[start, stop) of the longest run of True in a boolean array."""
    if not np.any(mask):
        return None
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    d = np.diff(m)
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    i = int(np.argmax(stops - starts))
    return int(starts[i]), int(stops[i])


def motion_start(cols: Mapping[str, np.ndarray]) -> int:
    """Index of the first row whose reference speed reaches half its median moving speed."""
    if not all(f"ref_v{a}_m_s" in cols for a in "xyz"):
        return 0
    speed = np.sqrt(sum(np.asarray(cols[f"ref_v{a}_m_s"], float) ** 2 for a in "xyz"))
    moving = speed[speed > 1e-6]
    if moving.size == 0:
        return 0
    idx = np.flatnonzero(speed >= 0.5 * float(np.median(moving)))
    return int(idx[0]) if idx.size else 0


def select_window(cols: Mapping[str, np.ndarray], window: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The analysed rows, with t_s rebased as the module docstring says, and a description."""
    t = np.asarray(cols["t_s"], float)
    n = t.size
    info: dict[str, Any] = {"request": window}
    if window == "all":
        lo, hi, t0 = 0, n, 0.0
        info["kind"] = "all rows"
    elif window == "auto":
        lo, hi = 0, n
        info["kind"] = "whole log"
        if "mode" in cols:
            run = _longest_run(np.asarray([str(m) == "OFFBOARD" for m in cols["mode"]]))
            if run:
                lo, hi = run
                info["kind"] = "longest OFFBOARD stretch"
        sub = {k: np.asarray(v)[lo:hi] for k, v in cols.items()}
        lo += motion_start(sub)
        t0 = float(t[lo]) if lo < n else 0.0
    else:
        try:
            a, b = window.split(":")
            t_lo = float(a) if a.strip() else -math.inf
            t_hi = float(b) if b.strip() else math.inf
        except ValueError:
            raise CliError(f"--window {window!r}: expected auto, all or T0:T1 (seconds)") from None
        idx = np.flatnonzero((t >= t_lo) & (t <= t_hi))
        if idx.size == 0:
            raise CliError(f"--window {window}: no rows in that time range (log spans {t[0]:.3f}..{t[-1]:.3f} s)")
        lo, hi = int(idx[0]), int(idx[-1]) + 1
        t0 = float(t[lo]) if math.isfinite(t_lo) else 0.0
        info["kind"] = "time range"
    if hi - lo < 2:
        raise CliError(f"the analysed window has {hi - lo} row(s); nothing to analyse")
    out = {k: np.asarray(v)[lo:hi] for k, v in cols.items()}
    out["t_s"] = np.asarray(out["t_s"], float) - t0
    info.update(first_row=lo, rows=hi - lo, t_start_logged_s=float(t[lo]), t_end_logged_s=float(t[hi - 1]),
                time_origin_logged_s=t0)
    return out, info


def infer_lap_s(cols: Mapping[str, np.ndarray]) -> float | None:
    """2 pi / omega of a circular reference (omega: least-squares slope of its unwrapped angle
    about the centre of its extent), or None if the reference is not a circle."""
    if not all(k in cols for k in ("ref_x_m", "ref_y_m", "t_s")):
        return None
    x, y, t = (np.asarray(cols[k], float) for k in ("ref_x_m", "ref_y_m", "t_s"))
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(t)
    x, y, t = x[ok], y[ok], t[ok]
    if t.size < 10:
        return None
    cx, cy = 0.5 * (x.max() + x.min()), 0.5 * (y.max() + y.min())
    r = np.hypot(x - cx, y - cy)
    r_med = float(np.median(r))
    if r_med < 0.1 or float(np.percentile(np.abs(r - r_med), 90)) > 0.05 * r_med:
        return None  # not a circle about one centre
    ang = np.unwrap(np.arctan2(y - cy, x - cx))
    if abs(ang[-1] - ang[0]) < math.pi:
        return None  # less than half a lap: no honest period
    omega = float(np.polyfit(t, ang, 1)[0])
    return 2.0 * math.pi / abs(omega) if omega else None


# ------------------------------------------------------------------ the command
def analyze(log: Path, out_dir: Path, *, lap_s: float | None = None, window: str = "auto",
            prefix: str = "") -> dict[str, Any]:
    """Plots into ``out_dir`` and the summary (also written as ``out_dir/summary.json``)."""
    from . import metrics
    from . import figures
    notes: list[str] = []
    cols = read_log(log, notes)
    sel, info = select_window(cols, window)
    lap_source = "given (--lap-s)"
    if lap_s is None:
        lap_s = infer_lap_s(sel)
        lap_source = "inferred from the circular reference" if lap_s else "none (no circular reference; use --lap-s)"
    numeric = {k: v for k, v in sel.items() if v.dtype.kind in "fiub"}
    skipped: dict[str, str] = {}
    paths = figures.plot_tracking_figures(numeric, out_dir, prefix=prefix, lap_s=lap_s, skipped=skipped,
                                          title=log.stem)
    summary = {
        "log": str(log), "table": str(find_table(log)), "read_notes": notes,
        "rows_in_log": int(np.asarray(cols["t_s"]).size), "window": info,
        "lap_s": lap_s, "lap_source": lap_source,
        "tracking": metrics.tracking_summary(numeric, lap_s),
        "plots": [p.name for p in paths], "skipped_plots": skipped,
        "log_meta": read_sidecar(log) or read_sidecar(find_table(log)),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{prefix}summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary
