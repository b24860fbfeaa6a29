"""The sensor stage (sensors.py): samples at their own simulated instants, noise from each
sensor's own seeded stream, so the measurements never depend on how the advances are split."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tiltrotor_sitl.core import frames
from tiltrotor_sitl.core.params import SimConfig
from tiltrotor_sitl.core.sensors import MAG_NED_GAUSS, RATE_HZ, Sensor, isa_altitude_m, isa_pressure_hpa
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.core.events import SegmentReference, SetReference

NOISY = dataclasses.replace(SimConfig(), simulation=dataclasses.replace(
    SimConfig().simulation, seed=7, accel_noise_m_s2=0.2, gyro_noise_rad_s=0.02, gps_noise_m=0.5,
    baro_noise_hpa=0.05, mag_noise_gauss=0.005))
#: a flight with events at fixed simulated times: climb, then a sideways move with a yaw turn
EVENTS_AT_US = {
    0: SegmentReference(position_enu_m=(0.0, 0.0, 1.0)),
    400_000: SegmentReference(position_enu_m=(1.5, -1.0, 2.0), yaw_rad=0.8, t0_us=400_000),
    900_000: SegmentReference(position_enu_m=(0.0, 0.0, 2.0), velocity_enu_m_s=(0.5, 0.0, 0.0), t0_us=900_000),
}
END_US = 1_400_000


def fly(chunks_us) -> tuple[dict, Simulation]:
    """Fly the scripted flight, stopping where ``chunks_us`` says (cycled) and at every event;
    returns every sample seen, per sensor: {instant: values}."""
    sim = Simulation(NOISY, reference=EVENTS_AT_US[0], origin_alt_m=488.0)
    seen: dict[str, dict[int, tuple]] = {"imu": {}, "gnss": {}, "baro": {}, "mag": {}}
    k = 0
    while sim.t_us < END_US:
        nxt = min([t for t in EVENTS_AT_US if t > sim.t_us] + [END_US, sim.t_us + chunks_us[k % len(chunks_us)]])
        k += 1
        evs = [SetReference(EVENTS_AT_US[sim.t_us])] if sim.t_us in EVENTS_AT_US and sim.t_us > 0 else []
        m = sim.advance((nxt - sim.t_us) // sim.dt_us, evs).measured
        seen["imu"][m.imu_t_us] = (m.accel_flu_m_s2, m.gyro_flu_rad_s)
        seen["gnss"][m.gnss_t_us] = (m.gnss_position_enu_m, m.gnss_velocity_enu_m_s)
        seen["baro"][m.baro_t_us] = (m.pressure_hpa, m.pressure_altitude_m, m.temperature_c)
        seen["mag"][m.mag_t_us] = m.mag_flu_gauss
    return seen, sim


REFERENCE, _ = fly([1000])  # one physics step at a time: every sample instant is seen


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(1, 60), min_size=1, max_size=6))
def test_samples_do_not_depend_on_where_the_loop_stops(chunks_ms):
    seen, sim = fly([c * 1000 for c in chunks_ms])
    for sensor, samples in seen.items():
        for t, values in samples.items():
            assert REFERENCE[sensor][t] == values, (sensor, t)  # bit-identical, at its own instant
    assert sim.t_us == END_US


def test_rates_instants_and_that_the_vehicle_moved():
    assert [len(REFERENCE[s]) for s in ("imu", "gnss", "baro", "mag")] == [
        END_US // int(1e6 / RATE_HZ[s]) + 1 for s in (Sensor.IMU, Sensor.GNSS, Sensor.BARO, Sensor.MAG)]
    assert all(t % 4000 == 0 for t in REFERENCE["imu"]) and all(t % 100_000 == 0 for t in REFERENCE["gnss"])
    gnss = REFERENCE["gnss"]
    assert gnss[1_400_000][0][2] > 1.0 and gnss[0][0][2] < 0.5 + 2.5  # it climbed (noise 0.5 m)


def test_noise_statistics_and_independent_streams():
    seen, _ = fly([1000])
    sim = Simulation(dataclasses.replace(NOISY, plant=dataclasses.replace(NOISY.plant, ground=True)),
                     reference=SegmentReference(), armed=False, origin_alt_m=488.0)
    acc, gyro, baro = [], [], []
    for _ in range(2000):  # 8 s on the ground at rest: truth (0, 0, g), 0, ISA(488 m)
        m = sim.advance(4).measured
        acc.append(m.accel_flu_m_s2)
        gyro.append(m.gyro_flu_rad_s)
        baro.append(m.pressure_hpa)
    acc, gyro = np.array(acc), np.array(gyro)
    assert acc.mean(axis=0) == pytest.approx([0.0, 0.0, 9.8], abs=0.03)
    assert acc.std(axis=0) == pytest.approx([0.2] * 3, rel=0.1)
    assert gyro.std(axis=0) == pytest.approx([0.02] * 3, rel=0.1)
    assert np.std(baro) == pytest.approx(0.05, rel=0.15)
    assert np.mean(baro) == pytest.approx(isa_pressure_hpa(488.0), abs=0.01)
    # each sensor has its own stream: switching the magnetometer's noise off leaves the IMU's
    quiet = dataclasses.replace(NOISY, simulation=dataclasses.replace(NOISY.simulation, mag_noise_gauss=0.0))
    a = Simulation(NOISY, reference=SegmentReference((0, 0, 1)))
    b = Simulation(quiet, reference=SegmentReference((0, 0, 1)))
    for _ in range(50):
        ma, mb = a.advance(10).measured, b.advance(10).measured
        assert ma.accel_flu_m_s2 == mb.accel_flu_m_s2 and ma.gnss_position_enu_m == mb.gnss_position_enu_m
    assert ma.mag_flu_gauss != mb.mag_flu_gauss


def test_noiseless_models_isa_and_the_earth_field_in_the_body_frame():
    quiet = SimConfig()
    yaw = math.pi / 2  # facing north (ENU yaw 90 deg): body x = north
    sim = Simulation(quiet, reference=SegmentReference((0, 0, 0), yaw_rad=yaw), armed=False, origin_alt_m=488.0)
    from tiltrotor_sitl.core.events import ResetState
    sim.apply([ResetState((0.0, 0.0, 10.0), yaw)])
    m = sim.snapshot().measured
    assert m.pressure_hpa == pytest.approx(isa_pressure_hpa(498.0)) and m.pressure_altitude_m == pytest.approx(498.0)
    assert isa_altitude_m(isa_pressure_hpa(1234.5)) == pytest.approx(1234.5)
    # FLU body facing north: forward = north, left = west, up = up
    n, e, d = MAG_NED_GAUSS
    assert frames.flu_to_frd(m.mag_flu_gauss) == pytest.approx((n, e, d), abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: sum(c * c for c in q) > 0.01),
       st.lists(st.floats(-10, 10), min_size=3, max_size=3))
def test_world_to_body_is_the_transpose_of_quat_to_matrix(q, v):
    n = math.sqrt(sum(c * c for c in q))
    q = [c / n for c in q]
    assert frames.world_to_body(q, v) == pytest.approx(tuple(frames.quat_to_matrix(q).T @ np.array(v)), abs=1e-9)
