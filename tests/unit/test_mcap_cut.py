"""An MCAP state log cut at any byte (a kill or a full disk) reads as the rows of its complete
chunks, in order, or is refused with one CliError line: never another exception.

A full disk once cut a file inside the MessageIndex records after its last chunk, and the
streaming reader ended in ``struct.error`` (test_hardening_mcap_disk, 1 run in 3 beside two
CPU burners), which ``analyze`` reported as "not a readable MCAP table" and so lost the rows."""

from __future__ import annotations

import json

from mcap.writer import CompressionType, Writer

from tiltrotor_sitl.analysis.logs import MCAP_STATE_SCHEMA_PREFIX, _read_mcap
from tiltrotor_sitl.errors import CliError

ROWS = 40


def _log(path) -> bytes:
    """A state log in small chunks (about 5 rows each), as the logger's channels shape it."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=512, compression=CompressionType.NONE)
        w.start()
        schema = w.register_schema(f"{MCAP_STATE_SCHEMA_PREFIX}1", "jsonschema", b"{}")
        channel = w.register_channel("/vehicle/1/state", "json", schema)
        for seq in range(ROWS):
            row = {"seq": seq, "t_us": seq * 20_000, "t_s": seq * 0.02, "x_m": 0.1 * seq, "sysid": 1}
            w.add_message(channel, log_time=seq * 20_000_000, publish_time=seq * 20_000_000,
                          data=json.dumps(row).encode())
        w.finish()
    return path.read_bytes()


def test_a_log_cut_at_every_byte_reads_a_prefix_of_its_rows_or_one_cli_error(tmp_path):
    whole = _log(tmp_path / "whole.mcap")
    cut = tmp_path / "cut.mcap"
    seen_rows = set()
    for end in range(len(whole) + 1):
        cut.write_bytes(whole[:end])
        notes: list[str] = []
        try:
            table = _read_mcap(cut, notes)
        except CliError as exc:
            assert "\n" not in str(exc)
            continue
        seq = table.column("seq").to_pylist()
        assert seq == list(range(len(seq))), end  # a prefix, in order, no gap
        seen_rows.add(len(seq))
    assert ROWS in seen_rows and len(seen_rows) > 5  # several chunk boundaries were crossed
