"""One definition of the state row: inserting a column shifts no other field.

An edited copy of the package, with a column group inserted near the front of layout.STATE_ROW
(in the state table, the Zenoh sample and so the logger) and a snapshot-only extra, gives every
consumer (the kernel's row, the Snapshot, the Zenoh sample, the logger's row, the run folder's
state.csv) the same value for every old name as the unedited package.  Both sides run in a
subprocess with numba's JIT off (NUMBA_DISABLE_JIT=1): the same pure-Python arithmetic on both
sides, so they compare exactly, and no compiled kernel is involved (the edited copy has no C
extension; a stale one would be refused by its layout fingerprint, core/backend.py).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# ------------------------------------------------------------------ an inserted column
_PROBE = r'''
import json, sys
import numpy as np, pyarrow.csv as pacsv
from pathlib import Path
from tiltrotor_sitl.core import backend, layout
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.core.events import SegmentReference, SetReference
from tiltrotor_sitl.core.snapshot import Snapshot
from tiltrotor_sitl.service.sinks import VehicleStatus
from tiltrotor_sitl.telemetry import log_schema, zenoh_sink
from tiltrotor_sitl.telemetry.recorder import RunRecorder
out = Path(sys.argv[1])
sim = Simulation(reference=SegmentReference(position_enu_m=(0.0, 0.0, 2.0)))
sim.advance(150)
sim.advance(100, [SetReference(SegmentReference(position_enu_m=(1.0, -0.5, 2.5), velocity_enu_m_s=(0.3, 0.2, 0.1),
                                                 yaw_rad=0.4, t0_us=sim.t_us))])
snap = sim.snapshot()
row = np.empty(layout.N_LOG)
backend.write_log_row(row, sim.t_us * 1e-6, sim.X, sim.D)
status = VehicleStatus(system_id=1, mode="OFFBOARD", armed=True, landed_state="IN_AIR")
sample = zenoh_sink.state_sample(0, snap, status, 1)
logged, problem = log_schema.validate_state(json.loads(zenoh_sink.encode_json(sample)), 1)
rec = RunRecorder(out, 0, 20_000)
rec.publish(snap, status)
rec.close()
csv = pacsv.read_csv(out / "state.csv")
fields = {f: getattr(snap, f) for f in Snapshot._fields if f not in ("exit_reason", "measured", "values")}
print(json.dumps({
    "row": dict(zip(layout.LOG_COLUMNS, row.tolist())),
    "snapshot_columns": dict(zip(layout.SNAPSHOT_COLUMNS, snap.values)),
    "fields": fields, "sample": sample, "logged": logged, "problem": problem,
    "csv": {c: csv.column(c)[0].as_py() for c in csv.column_names},
}))
'''


def _probe(package_root: Path, tmp: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(package_root), NUMBA_DISABLE_JIT="1",
               NUMBA_CACHE_DIR=str(tmp / "numba-cache"))
    tmp.mkdir(parents=True, exist_ok=True)
    p = subprocess.run([sys.executable, "-c", _PROBE, str(tmp)], env=env, cwd=tmp, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


def _inserted_copy(dst: Path) -> Path:
    """The package with a two-column group inserted near the front of STATE_ROW (in the
    state table, the Zenoh sample and so the logger) and a one-column extra before the others."""
    shutil.copytree(ROOT / "tiltrotor_sitl", dst / "tiltrotor_sitl",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc", "*.so"))
    k = dst / "tiltrotor_sitl" / "core" / "layout.py"
    text = k.read_text()
    anchor = '    ("position_enu_m", ("x_m", "y_m", "z_m"), TABLE | SAMPLE),\n'
    extra = '    ("reference_clamped", ("ref_clamped",), FLAG),'
    assert anchor in text and extra in text
    text = text.replace(anchor, '    ("inserted", ("inserted_a", "inserted_b"), TABLE | SAMPLE),\n' + anchor)
    text = text.replace(extra, '    ("inserted_extra", ("inserted_c",), 0),\n' + extra)
    k.write_text(text)
    return dst


def test_an_inserted_column_shifts_no_other_field(tmp_path):
    before = _probe(ROOT, tmp_path / "before")
    edited = _inserted_copy(tmp_path / "edited")
    after = _probe(edited, tmp_path / "after")
    assert after["problem"] is None and before["problem"] is None
    # the edit really moved the offsets
    assert list(after["row"]).index("x_m") == list(before["row"]).index("x_m") + 2
    assert "inserted_a" in after["sample"] and "inserted_a" in after["logged"] and "inserted_a" in after["csv"]
    assert "inserted_c" in after["snapshot_columns"]
    # and every consumer still has every old name with the old value
    assert after["fields"] == before["fields"]
    for part in ("row", "snapshot_columns", "sample", "logged", "csv"):
        for name, value in before[part].items():
            assert after[part][name] == value, (part, name)
