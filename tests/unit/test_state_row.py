"""One definition of the state row: kernel.STATE_ROW names every column once;
the state-table row, the Snapshot, the Zenoh state sample, the logger's row, the run folder's
state.csv and the logger's MAVLink rows all find their numbers in it by name.

From one state, every consumer agrees with the kernel's row *by name*, and the row agrees with
the state X / diagnostics D by meaning (X_P, D_REF_PX ... are the kernel's own state layout, not
the row's), so a column that moved would show as a mismatch.  The companion
tests/integration/test_state_row_insertion.py inserts a column into an edited copy of the package.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.csv as pacsv
import pytest

from tiltrotor_sitl.core import frames, kernel
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.core.events import SegmentReference, SetReference
from tiltrotor_sitl.core.snapshot import Snapshot
from tiltrotor_sitl.service.sinks import VehicleStatus
from tiltrotor_sitl.telemetry import log_schema, zenoh_sink
from tiltrotor_sitl.telemetry.log_sources import _mavlink_rows
from tiltrotor_sitl.telemetry.recorder import RunRecorder

STATUS = VehicleStatus(system_id=1, mode="OFFBOARD", armed=True, landed_state="IN_AIR")


def _flying_sim() -> Simulation:
    """A vehicle in the air tracking a moving setpoint: no column is trivially zero."""
    sim = Simulation(reference=SegmentReference(position_enu_m=(0.0, 0.0, 2.0)))
    sim.advance(3000)
    sim.advance(1500, [SetReference(SegmentReference(position_enu_m=(1.0, -0.5, 2.5), velocity_enu_m_s=(0.3, 0.2, 0.1),
                                                     yaw_rad=0.4, t0_us=sim.t_us))])
    return sim


def _row(sim: Simulation) -> dict[str, float]:
    row = np.empty(kernel.N_LOG)
    kernel.write_log_row(row, sim.t_us * 1e-6, sim.X, sim.D)
    return dict(zip(kernel.LOG_COLUMNS, row.tolist(), strict=True))


def test_the_row_means_the_state_it_was_written_from():
    sim = _flying_sim()
    row, X, D = _row(sim), sim.X, sim.D
    by_meaning = {
        "t_s": [sim.t_us * 1e-6],
        "position_enu_m": X[kernel.X_P:kernel.X_P + 3], "velocity_enu_m_s": X[kernel.X_V:kernel.X_V + 3],
        "euler_rad": kernel.euler_zyx(X[kernel.X_Q:kernel.X_Q + 4]), "quat_enu_flu": X[kernel.X_Q:kernel.X_Q + 4],
        "omega_flu_rad_s": X[kernel.X_W:kernel.X_W + 3], "rotor_speed_rad_s": X[kernel.X_ROT:kernel.X_ROT + 4],
        "tilt_rad": X[kernel.X_TILT:kernel.X_TILT + 4],
        "reference_position_enu_m": D[kernel.D_REF_PX:kernel.D_REF_PX + 3],
        "reference_velocity_enu_m_s": D[kernel.D_REF_VX:kernel.D_REF_VX + 3],
        "error_enu_m": D[kernel.D_REF_PX:kernel.D_REF_PX + 3] - X[kernel.X_P:kernel.X_P + 3],
        "error_m": [math.dist(D[kernel.D_REF_PX:kernel.D_REF_PX + 3], X[kernel.X_P:kernel.X_P + 3])],
        "det_ratio": [D[kernel.D_DET_RATIO]], "clipped": [D[kernel.D_CLIPPED]], "gait_phase": [D[kernel.D_PHASE]],
        "roll_ref_rad": [D[kernel.D_PHI_REF]], "pitch_ref_rad": [D[kernel.D_THETA_REF]],
    }
    table_groups = [(g, cols) for g, cols, where in kernel.STATE_ROW if where & kernel.TABLE]
    assert sorted(g for g, _ in table_groups) == sorted(by_meaning)  # every table group is checked
    for group, cols in table_groups:
        got = [row[c] for c in cols]
        assert got == pytest.approx(list(map(float, by_meaning[group])), rel=1e-12, abs=1e-12), group
    assert abs(row["x_m"] - row["ref_x_m"]) > 1e-3 and row["ref_vx_m_s"] == pytest.approx(0.3)


def test_snapshot_row_sample_logger_and_state_csv_agree_by_name(tmp_path):
    sim = _flying_sim()
    row = _row(sim)
    snap = sim.snapshot()
    # the Snapshot's table row is the kernel's row, column for column
    assert dict(zip(kernel.LOG_COLUMNS, snap.table_row, strict=True)) == row
    # every Snapshot field that is a group of the definition holds that group's columns
    named = {g: cols for g, cols, _ in kernel.STATE_ROW}
    fields = [f for f in Snapshot._fields if f in named]
    assert len(fields) >= 15
    for f in fields:
        value = getattr(snap, f)
        got = list(value) if isinstance(value, tuple) else [value]
        want = [snap.column(c) for c in named[f]]
        if isinstance(value, bool):
            want = [w > 0.0 for w in want]
        assert got == want, f
        for c, w in zip(named[f], want):
            if c in row:
                assert (row[c] > 0.0 if isinstance(value, bool) else row[c]) == w, c
    assert snap.reference_yaw_rad == sim.D[kernel.D_REF_YAW]
    assert snap.saturated_steps == int(sim.C[kernel.C_SAT_STEPS]) and isinstance(snap.saturated_steps, int)
    # the Zenoh sample: the same numbers under the same names
    sample = zenoh_sink.state_sample(7, snap, STATUS, 1)
    assert set(zenoh_sink.STATE_FIELDS) <= set(sample)
    for name in zenoh_sink.STATE_FIELDS:
        want = row[name] if name in row else snap.column(name)
        assert sample[name] == want, name
    assert sample["ref_yaw_rad"] == snap.reference_yaw_rad and sample["saturated_steps"] == snap.saturated_steps
    # the logger's row of that sample (through its JSON, as the logger receives it)
    logged, problem = log_schema.validate_state(json.loads(zenoh_sink.encode_json(sample)), 1)
    assert problem is None
    for name in log_schema.LOG_COLUMN_NAMES:
        if name in row:
            assert logged[name] == row[name], name
    # the run folder's state.csv: the recorder is a sink fed the same snapshot
    rec = RunRecorder(tmp_path, 0, 20_000)
    rec.publish(snap, STATUS)
    rec.close()
    table = pacsv.read_csv(tmp_path / "state.csv")
    assert table.column_names == list(kernel.LOG_COLUMNS)
    assert {c: table.column(c)[0].as_py() for c in table.column_names} == row


def _mavlink_frames(snap: Snapshot) -> list:
    """ATTITUDE, POSITION_TARGET_LOCAL_NED, LOCAL_POSITION_NED of a snapshot, as a vehicle sends them."""
    from pymavlink.dialects.v20 import common as M
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    phi, theta, psi = frames.euler_zyx_from_matrix(frames.quat_to_matrix(frames.quat_enu_flu_to_ned_frd(
        snap.quat_enu_flu)))
    rates = frames.flu_to_frd(snap.omega_flu_rad_s)
    p, v = frames.enu_to_ned(snap.position_enu_m), frames.enu_to_ned(snap.velocity_enu_m_s)
    rp, rv = frames.enu_to_ned(snap.reference_position_enu_m), frames.enu_to_ned(snap.reference_velocity_enu_m_s)
    ms = snap.t_us // 1000
    msgs = [M.MAVLink_attitude_message(ms, phi, theta, psi, *rates),
            M.MAVLink_position_target_local_ned_message(ms, 1, 0, *rp, *rv, 0, 0, 0,
                                                        frames.yaw_enu_to_ned(snap.reference_yaw_rad), 0),
            M.MAVLink_local_position_ned_message(ms, *p, *v)]
    return [mav.decode(bytearray(m.pack(mav))) for m in msgs]


class _Conn:
    def __init__(self, msgs):
        self.msgs = list(msgs)

    def recv_match(self, blocking=True):
        return self.msgs.pop(0) if self.msgs else None


def test_the_loggers_mavlink_rows_name_the_same_columns():
    snap = _flying_sim().snapshot()
    rows = [r for r in _mavlink_rows(_Conn(_mavlink_frames(snap)), 1, True) if r is not None]
    assert len(rows) == 1
    row = rows[0]
    numeric = [k for k in row if k not in log_schema.STATE_META_TYPES]
    groups = ("t_s", "position_enu_m", "velocity_enu_m_s", "euler_rad", "quat_enu_flu", "omega_flu_rad_s",
              "reference_position_enu_m", "reference_velocity_enu_m_s", "reference_yaw_rad", "error_enu_m", "error_m")
    named = {g: cols for g, cols, _ in kernel.STATE_ROW}
    assert sorted(numeric) == sorted(c for g in groups for c in named[g])  # the definition's names, no others
    for name in numeric:
        want = snap.column(name)
        if name.endswith("yaw_rad") or name in ("roll_rad", "pitch_rad"):
            assert math.remainder(row[name] - want, 2 * math.pi) == pytest.approx(0.0, abs=1e-5), name
        elif name == "t_s":
            assert row[name] == pytest.approx(want, abs=1e-3)
        else:  # MAVLink carries float32
            assert row[name] == pytest.approx(want, rel=1e-5, abs=1e-5), name


def test_every_snapshot_field_is_in_the_definition_or_the_loops_own():
    named = {g for g, _, _ in kernel.STATE_ROW}
    own = {"t_us", "armed", "on_ground", "exit_reason", "measured", "values"}
    assert set(Snapshot._fields) <= named | own
    # the published sample keeps today's order (the logger's file columns follow it)
    assert zenoh_sink.STATE_FIELDS[:4] == ("t_s", "x_m", "y_m", "z_m")
    assert zenoh_sink.STATE_INT_FIELDS == {"saturated_steps"}
