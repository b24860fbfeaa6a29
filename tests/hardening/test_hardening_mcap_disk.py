"""Issue 13 (MCAP full disk) with issue 11's rules: ``log --out X.mcap`` on a disk that fills
mid-run, for real: a 256 KiB tmpfs (root) or RLIMIT_FSIZE (EFBIG, anyone).

The logger stops with its one stop line naming the OS's reason and exits 1, with no traceback and
none of the SDK's per-message warnings; the file keeps every byte written before: the ``mcap``
library's streaming reader reads every row the stop line counts (the chunks up to the last
complete one; the file has no summary), in order by ``seq`` without a gap, and ``analyze`` reads
it with a note (README "Live 3-D view and MCAP logs").
"""

from __future__ import annotations

import json
import os
import resource
import signal
import struct
import subprocess
import sys

import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader

from support.logger_harness import ROOT, stop_line

TMPFS_KB = 256
FSIZE_LIMIT = 192 * 1024


def _tmpfs(path, size_kb: int) -> bool:
    path.mkdir()
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)],
                          capture_output=True).returncode == 0


def _fsize_limit(limit: int):
    def pre():  # EFBIG instead of SIGXFSZ beyond the limit, as a quota or a small disk gives
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


def _state_rows(path) -> tuple[list[dict], str | None]:
    """The state messages a streaming reader gets, and how its reading ended (None: cleanly)."""
    rows, ended = [], None
    with open(path, "rb") as f:
        try:
            for schema, _channel, message in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False):
                if schema is not None and schema.name.startswith("tiltrotor.log/"):
                    rows.append(json.loads(message.data))
        except (McapError, EOFError, ValueError, struct.error) as exc:  # as analysis/logs.py: a cut record's fields
            ended = type(exc).__name__
    return rows, ended


@pytest.mark.parametrize("disk", ["tmpfs", "RLIMIT_FSIZE"])
def test_a_full_disk_mid_mcap_log_is_one_stop_line_and_a_readable_file(vehicle, tmp_path, disk):
    where = tmp_path / "disk"
    if disk == "tmpfs":
        if os.geteuid() != 0 or not _tmpfs(where, TMPFS_KB):
            pytest.skip("cannot mount a tmpfs here (not root)")
    else:
        where.mkdir()
    out = where / "full.mcap"
    proc = None
    try:
        proc = subprocess.Popen([sys.executable, "-m", "tiltrotor_sitl.cli", "log", "--zenoh-connect", vehicle.endpoint,
                                 "--out", str(out), "--flush-s", "0.05", "--wait", "300"], cwd=ROOT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"}, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True,
                                preexec_fn=_fsize_limit(FSIZE_LIMIT) if disk == "RLIMIT_FSIZE" else None)
        while not vehicle.sink._pub_state.matching_status.matching and proc.poll() is None:
            vehicle.publish(1)
        for _ in range(400):  # bounded: 400 x 100 samples, far more than the disk holds
            if proc.poll() is not None:
                break
            vehicle.publish(100)
        stdout, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 1, (proc.returncode, stdout[-2000:], stderr[-2000:])
        assert "Traceback" not in stderr and "error logging message" not in stderr, stderr[-2000:]
        line = stop_line(stdout)
        assert "write failed" in line and ("No space left on device" in line or "File too large" in line), line
        on_disk = int(line.split(" rows on disk")[0].rsplit(" ", 1)[-1])
        rows, ended = _state_rows(out)
        assert ended is not None  # no summary: the failed write left the file without its end
        assert len(rows) >= on_disk > 0, (len(rows), line)
        seqs = [r["seq"] for r in rows]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "a gap in what the reader sees"
        a = subprocess.run([sys.executable, "-m", "tiltrotor_sitl.cli", "analyze", str(out), "--window", "all",
                            "--out", str(tmp_path / "an")], cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert a.returncode == 0 and "last complete chunk" in a.stdout + a.stderr, (a.stdout[-1500:], a.stderr[-1500:])
        print(f"\nMCAP full disk ({disk}): exit 1, '{line.split('; ', 1)[-1][:90]}', {len(rows)} rows read "
              f"({on_disk} counted), reader ended with {ended}, {out.stat().st_size} bytes")
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(10)
        if disk == "tmpfs":
            subprocess.run(["umount", "-l", str(where)], capture_output=True)
