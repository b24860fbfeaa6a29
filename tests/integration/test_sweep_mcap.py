"""Issue 13: ``sweep --mcap`` keeps each case's state table as an MCAP log (the logger's
channels, ``telemetry.log_mcap``), and ``analyze SWEEP_DIR`` reads the kept tables, MCAP or
Parquet.  A real embedded Dask cluster (one worker), short cases.  A disk that fills during
``sweep --mcap`` (a 1 MiB tmpfs) ends the sweep with one line, and every batch written before
it is whole."""

from __future__ import annotations

import json
import os
import subprocess

import pyarrow.dataset as ds
import pytest
from mcap.reader import make_reader

from support.service import run_cli

#: two short cases, one per gait
SPEC = "\n".join(["[sweep]", "seed = 3", "[base.run]", "duration_s = 1.0", 'reference = "circle"', "[grid]",
                  'gait = ["gait1", "gait2"]', ""])


def test_sweep_keeps_mcap_tables_and_the_report_reads_them(tmp_path):
    spec = tmp_path / "two.toml"
    spec.write_text(SPEC)
    out = tmp_path / "sweep"
    r = run_cli("sweep", str(spec), "--out", str(out), "--workers", "1", "--progress", "never", "--mcap")
    assert r.returncode == 0, r.stderr
    results = ds.dataset(out / "results", format="parquet").to_table().to_pylist()
    assert len(results) == 2
    assert not (out / "tables").exists()  # --mcap alone: MCAP instead of Parquet
    for row in results:
        path = out / "mcap" / f"{row['case_id']}.mcap"
        with open(path, "rb") as f:  # indexed and summarised: the seeking reader's summary
            reader = make_reader(f)
            summary = reader.get_summary()
            topics = {c.topic for c in summary.channels.values()}
            assert {"/tf", "/scene", "/vehicle/1/state"} <= topics, topics
            schemas = {s.name for s in summary.schemas.values()}
            assert {"foxglove.FrameTransform", "foxglove.SceneUpdate"} <= schemas, schemas
            states = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=["/vehicle/1/state"])]
        # the table the worker ran: the last row is the case's end, the error the one it measured
        assert abs(states[-1]["t_s"] - row["t_end_s"]) <= 0.02  # within one 50 Hz row
        assert max(s["err_m"] for s in states) == row["max_error_m"]
        assert [s["seq"] for s in states] == list(range(len(states)))
    assert not list((out / "mcap").glob(".*"))  # no temporary file left

    a = run_cli("analyze", str(out), "--out", str(tmp_path / "report"))
    assert a.returncode == 0, a.stderr
    s = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert s["tables"]["kept"] == 2 and s["tables"]["formats"] == {"parquet": 0, "mcap": 2}
    by_id = {row["case_id"]: row["max_error_m"] for row in results}
    assert s["tables"]["max_error_m"] == by_id
    assert (tmp_path / "report" / "tracking_error_by_case.png").stat().st_size > 0

    # both formats: --keep-tables --mcap into a new folder; the report reads the Parquet tables
    both = tmp_path / "both"
    r = run_cli("sweep", str(spec), "--out", str(both), "--workers", "1", "--progress", "never", "--mcap",
                "--keep-tables")
    assert r.returncode == 0, r.stderr
    assert len(list((both / "mcap").glob("*.mcap"))) == 2
    assert len(list((both / "tables").glob("case_id=*/state.parquet"))) == 2
    a = run_cli("analyze", str(both), "--out", str(tmp_path / "report2"))
    assert a.returncode == 0, a.stderr
    s2 = json.loads((tmp_path / "report2" / "summary.json").read_text())
    assert s2["tables"]["formats"] == {"parquet": 2, "mcap": 0} and s2["tables"]["max_error_m"] == by_id


#: four cases of 10 s (about 450 KB of MCAP each) on a 1 MiB disk: the third cannot be written
FULL_SPEC = "\n".join(["[sweep]", "seed = 4", "[base.run]", "duration_s = 10.0", 'reference = "circle"', "[grid]",
                       '"simulation.initial_roll_rad" = [0.0, 0.05, 0.1, 0.15]', ""])


def test_a_full_disk_during_sweep_mcap_is_one_line_and_keeps_whole_batches(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1024k", "tmpfs", str(disk)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        spec = tmp_path / "full.toml"
        spec.write_text(FULL_SPEC)
        out = disk / "sweep"
        r = run_cli("sweep", str(spec), "--out", str(out), "--workers", "1", "--progress", "never", "--mcap")
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, (r.stdout, r.stderr[-3000:])
        assert "write failed" in lines[0] and "No space left on device" in lines[0], lines
        assert "the same command resumes" in lines[0]
        assert not [p.name for p in out.rglob(".*") if p.name != ".lock"]  # no temporary file left
        rows = ds.dataset(out / "results", format="parquet").to_table().to_pylist()
        assert 1 <= len(rows) < 4, len(rows)
        for row in rows:  # a row implies its table, whole: summary and every row of the case
            with open(out / "mcap" / f"{row['case_id']}.mcap", "rb") as f:
                reader = make_reader(f)
                assert reader.get_summary() is not None
                states = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/vehicle/1/state"])]
            assert max(s["err_m"] for s in states) == row["max_error_m"]
        print(f"\nsweep --mcap on a 1 MiB tmpfs: exit 2, '{lines[0][-120:]}', {len(rows)} of 4 cases whole")
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)
