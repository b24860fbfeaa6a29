"""Simulation API: the integer-us clock, determinism, events and the options beyond the paper."""

import dataclasses

import numpy as np
import pytest

from tiltrotor_sitl.core import frames
from tiltrotor_sitl.core import kernel
from tiltrotor_sitl.core.params import SimConfig
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.core.events import (Arm, CircleReference, Disarm, ResetState, SegmentReference, SetConfig,
                                        SetReference)
from tiltrotor_sitl.core.snapshot import ExitReason

CFG = SimConfig()


def test_clock_counts_integer_microseconds():
    sim = Simulation(CFG)
    snap = sim.step()
    assert snap.t_us == 1000 and isinstance(snap.t_us, int)
    snap = sim.advance(999)
    assert snap.t_us == 1_000_000


def test_same_config_and_seed_give_bit_identical_output_also_with_noise():
    cfg = dataclasses.replace(CFG, simulation=dataclasses.replace(
        CFG.simulation, seed=42, accel_noise_m_s2=0.1, gyro_noise_rad_s=0.01, gps_noise_m=0.5))
    runs = []
    for _ in range(2):
        sim = Simulation(cfg)
        snaps = [sim.advance(50) for _ in range(40)]
        runs.append(snaps)
    assert runs[0] == runs[1]
    other = Simulation(dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, seed=43)))
    assert [other.advance(50) for _ in range(40)][-1].measured != runs[0][-1].measured


def test_step_by_step_equals_the_batch_run():
    a = Simulation(CFG)
    for _ in range(3000):
        a.step()
    b = Simulation(CFG)
    b.run(3_000_000, 10_000)
    np.testing.assert_array_equal(a.X, b.X)


def test_events_apply_at_the_next_control_step():
    sim = Simulation(CFG, reference=SegmentReference())
    sim.advance(2000)
    target = SegmentReference(position_enu_m=(1.0, 2.0, 3.0), t0_us=sim.t_us)
    snap = sim.step([SetReference(target)])
    assert snap.reference_position_enu_m == (1.0, 2.0, 3.0)


def test_held_setpoint_extrapolates_along_its_velocity():
    sim = Simulation(CFG, reference=SegmentReference(position_enu_m=(0, 0, 0), velocity_enu_m_s=(1.0, 0, 0)))
    snap = sim.advance(2000)
    assert snap.reference_position_enu_m[0] == pytest.approx(1.999, abs=1e-9)  # ref at the last step's t


def test_hover_reference_settles_at_the_origin():
    sim = Simulation(CFG, reference=SegmentReference(position_enu_m=(0.5, -0.5, 1.0)))
    snap = sim.advance(15_000)
    assert snap.error_m < 1e-3
    assert abs(snap.euler_rad[0]) < 1e-3 and abs(snap.euler_rad[1]) < 1e-3


def test_disarmed_vehicle_falls_and_the_ground_stops_it():
    cfg = dataclasses.replace(CFG, plant=dataclasses.replace(CFG.plant, ground=True),
                              simulation=dataclasses.replace(CFG.simulation, initial_position_enu_m=(0, 0, 2.0),
                                                             initial_rotor_speed_rad_s=0.0))
    sim = Simulation(cfg, reference=SegmentReference(position_enu_m=(0, 0, 2.0)), armed=False)
    snap = sim.advance(3000)
    assert snap.position_enu_m[2] == 0.0 and snap.on_ground
    assert snap.velocity_enu_m_s == (0.0, 0.0, 0.0)
    assert snap.measured.accel_flu_m_s2[2] == pytest.approx(9.8)
    # arm and climb off the ground to 1 m
    snap = sim.advance(8000, [Arm(), SetReference(SegmentReference(position_enu_m=(0, 0, 1.0), t0_us=sim.t_us))])
    assert snap.position_enu_m[2] == pytest.approx(1.0, abs=0.01) and not snap.on_ground
    snap = sim.advance(10, [Disarm()])
    assert snap.rotor_speed_rad_s == (0.0, 0.0, 0.0, 0.0)


def test_failed_run_stops_and_reset_recovers():
    sim = Simulation(dataclasses.replace(CFG, gait="gait2"))
    snap = sim.advance(5000)
    assert snap.exit_reason is ExitReason.LOST_CONTROL
    t_fail = snap.t_us
    assert sim.advance(100).t_us == t_fail  # a failed run does not advance
    snap = sim.advance(10, [ResetState(position_enu_m=(0, 0, 0))])
    assert snap.exit_reason is ExitReason.RUNNING and not snap.armed


@pytest.mark.parametrize("option", [
    dict(gyroscopic=True),
    dict(rotor_time_constant_s=0.01),
    dict(tilt_time_constant_s=0.02, tilt_rate_max_rad_s=2.0),
    dict(drag_N_s_m=0.05, wind_enu_m_s=(1.0, 0.0, 0.0)),
])
def test_options_beyond_the_paper_still_track(option):
    cfg = dataclasses.replace(CFG, plant=dataclasses.replace(CFG.plant, **option))
    res = Simulation(cfg).run(70_000_000, 10_000)
    assert res.exit_reason is ExitReason.COMPLETED
    err = res.table[:, kernel.LOG_COLUMNS.index("err_m")]
    assert err[-1] < 0.1


def test_rotor_lag_makes_the_speeds_lag_the_command():
    cfg = dataclasses.replace(CFG, plant=dataclasses.replace(CFG.plant, rotor_time_constant_s=0.05))
    sim = Simulation(cfg)
    snap = sim.advance(1)
    # the first command is far from the initial 300 rad/s; a 50 ms lag moves only 2% in 1 ms
    cmd = sim.D[kernel.D_CMD1:kernel.D_CMD1 + 4]
    moved = np.abs(np.array(snap.rotor_speed_rad_s) - np.array([-300, 300, -300, 300]))
    assert np.all(moved <= 0.021 * np.abs(cmd - np.array([-300, 300, -300, 300])) + 1e-9)


def test_wind_with_drag_pushes_a_disarmed_vehicle_downwind():
    cfg = dataclasses.replace(CFG, plant=dataclasses.replace(CFG.plant, drag_N_s_m=0.1, wind_enu_m_s=(3.0, 0, 0)))
    sim = Simulation(cfg, armed=False)
    snap = sim.advance(1000)
    assert snap.velocity_enu_m_s[0] > 0


def test_gyroscopic_term_couples_the_axes():
    base = Simulation(CFG, armed=False)
    gyro = Simulation(dataclasses.replace(CFG, plant=dataclasses.replace(CFG.plant, gyroscopic=True)), armed=False)
    for s in (base, gyro):
        s.X[kernel.X_W:kernel.X_W + 3] = (3.0, 2.0, 0.0)
        s.X[kernel.X_ROT:kernel.X_ROT + 4] = 0.0
    r0 = base.advance(100).omega_flu_rad_s[2]
    r1 = gyro.advance(100).omega_flu_rad_s[2]
    # r_dot = (Ixx - Iyy) p q / Izz < 0 for Ixx < Iyy; over 0.1 s with p, q ~ constant
    ixx, iyy, izz = CFG.vehicle.inertia_kg_m2
    assert r0 == 0.0
    assert r1 == pytest.approx((ixx - iyy) * 3.0 * 2.0 / izz * 0.1, rel=0.05)


def test_attitude_stays_orthonormal_over_a_long_run():
    sim = Simulation(CFG)
    sim.run(60_000_000, 100_000)
    q = sim.X[kernel.X_Q:kernel.X_Q + 4]
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    r = frames.quat_to_matrix(q)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


def test_the_batch_table_does_not_depend_on_how_the_run_is_cut():
    """run() hands the kernel stretches of RUN_BLOCK_ROWS rows, or 1 s with a progress callback:
    the table is the same to the bit, and stored one contiguous array per column."""
    ticks = []
    tables = [Simulation(CFG).run(30_000_000, 10_000).table,
              Simulation(CFG).run(30_000_000, 10_000, progress=ticks.append).table,
              Simulation(CFG).run(30_000_000, 10_000, chunk_us=7_000).table]
    assert ticks[:2] == [1_000_000, 2_000_000] and ticks[-1] == 30_000_000
    assert tables[0].shape == (3001, kernel.N_LOG) and tables[0].strides[0] == tables[0].itemsize  # by column
    for t in tables[1:]:
        assert t.tobytes() == tables[0].tobytes()


def test_a_failed_batch_run_keeps_only_its_rows():
    """A run that fails early gives back the memory it had set aside for the rest."""
    result = Simulation(dataclasses.replace(CFG, gait="gait2")).run(3_600_000_000, 10_000)
    assert result.exit_reason is ExitReason.LOST_CONTROL
    cols = result.table.T
    assert cols.base is None or cols.base.size == cols.size  # 360,002 rows were reserved
    assert result.table[-1, 0] == result.t_end_us * 1e-6  # its last row: the failure instant
