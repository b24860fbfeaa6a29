"""The sensor stage of the step: IMU, GNSS, barometer and magnetometer samples with their noise.

Pure data and functions: no sockets, no clock, no printing.  The stage sees the true state at
each sample's own simulated instant and answers with the latest sample of every sensor.

Rates (simulation time; PX4 SITL's usual sensor rates, decided here):

=============  ==========  ===================================================================
sensor         rate        model
=============  ==========  ===================================================================
IMU            250 Hz      specific force f_B / m (body FLU; the rotor force, paper eq. 2, as
                           the kernel computes it; on the ground the floor's reaction +g) and
                           body rates, each axis + N(0, accel_noise) / N(0, gyro_noise)
GNSS           10 Hz       position ENU + N(0, gps_noise) per axis; velocity ENU (noise-free)
barometer      50 Hz       ISA troposphere pressure at the AMSL altitude + N(0, baro_noise);
                           the pressure altitude is the ISA inverse of the noisy pressure
magnetometer   50 Hz       a constant earth field (MAG_NED_GAUSS) seen in the body frame,
                           each axis + N(0, mag_noise)
=============  ==========  ===================================================================

A period is rounded to a whole number of physics steps; sample k of a sensor is at
t = k * period.  Determinism (README "The vehicle core"): every sensor has its own generator, PCG64 seeded by
``SeedSequence([seed, sensor code])``, and sample k always uses the k-th block of ``dim``
standard normals of that stream (samples nobody looked at are drawn and dropped in bulk).
So a sample depends only on the seed, the sensor, its index and the true state at its
instant: never on how often the service loop stopped, or when input arrived.

Where the true state at an instant comes from: the simulation asks the kernel to log its
state-table row at every multiple of the sensor grid (the gcd of the periods) during an
advance, and hands the stage the row of each new sample's instant (sim.Simulation).

**Estimator seam.**  The controller flies on the true state (the paper's assumption: full
state feedback).  ``Measured`` is exposed beside the truth in every ``Snapshot``; an
estimator would sit between the two: ``estimate(measured history) -> state`` feeding the
controller instead of the kernel's X.  Flying on measurements is then a change in
sim.Simulation._run_kernel (pass the estimate as the controller's state), not here.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import frames

#: earth magnetic field at a mid-latitude home (PX4's default Zurich home), NED, gauss
MAG_NED_GAUSS = (0.21, 0.015, 0.43)
#: ISA troposphere: sea-level pressure (hPa), temperature (deg C), lapse rate (K/m), and the
#: barometric formula p = P0 (1 - K h)^E with h the AMSL altitude in m
ISA_P0_HPA = 1013.25
ISA_T0_C = 15.0
ISA_LAPSE_K_M = 0.0065
ISA_K_1_M = 2.25577e-5
ISA_EXPONENT = 5.25588


class Sensor(enum.IntEnum):
    """A sensor (its value indexes the stage's lists; value + 1 is its generator's code, the
    second word of its SeedSequence)."""

    IMU = 0
    GNSS = 1
    BARO = 2
    MAG = 3


_SENSORS = tuple(range(len(Sensor)))  # plain ints: enum iteration costs microseconds per loop


#: sample rates (Hz), and noise dimensions (standard normals per sample), in Sensor order
RATE_HZ = {Sensor.IMU: 250.0, Sensor.GNSS: 10.0, Sensor.BARO: 50.0, Sensor.MAG: 50.0}
NOISE_DIM = (6, 3, 1, 3)


class Truth(NamedTuple):
    """The true state at one instant, as far as the sensors need it (ENU / FLU, SI)."""

    t_us: int
    position_enu_m: tuple[float, float, float]
    velocity_enu_m_s: tuple[float, float, float]
    quat_enu_flu: tuple[float, float, float, float]  # (w, x, y, z), world <- body
    omega_flu_rad_s: tuple[float, float, float]
    specific_force_flu_m_s2: tuple[float, float, float]  # what an accelerometer measures
    on_ground: bool


class Measured(NamedTuple):
    """The latest sample of every sensor (each stamped with its own instant)."""

    imu_t_us: int
    accel_flu_m_s2: tuple[float, float, float]
    gyro_flu_rad_s: tuple[float, float, float]
    gnss_t_us: int
    gnss_position_enu_m: tuple[float, float, float]
    gnss_velocity_enu_m_s: tuple[float, float, float]
    baro_t_us: int
    pressure_hpa: float
    pressure_altitude_m: float  # AMSL, from the measured pressure
    temperature_c: float
    mag_t_us: int
    mag_flu_gauss: tuple[float, float, float]


@dataclass(frozen=True)
class NoiseStd:
    """Standard deviations of the white noise on each sensor (0 = noiseless)."""

    accel_m_s2: float = 0.0
    gyro_rad_s: float = 0.0
    gnss_m: float = 0.0
    baro_hpa: float = 0.0
    mag_gauss: float = 0.0


def isa_pressure_hpa(alt_amsl_m: float) -> float:
    return ISA_P0_HPA * max(0.0, 1.0 - ISA_K_1_M * alt_amsl_m) ** ISA_EXPONENT


def isa_altitude_m(pressure_hpa: float) -> float:
    return (1.0 - (max(pressure_hpa, 0.0) / ISA_P0_HPA) ** (1.0 / ISA_EXPONENT)) / ISA_K_1_M


#: the earth field in world ENU: (east, north, up) = (NED y, NED x, -NED z)
MAG_ENU_GAUSS = (MAG_NED_GAUSS[1], MAG_NED_GAUSS[0], -MAG_NED_GAUSS[2])


class SensorStage:
    """Every sensor's schedule, generator and latest sample.

    ``due(t_us)``: the sensors with a sample in (last sample, t_us] and that sample's instant;
    the caller supplies the truth at each instant to ``take``, then calls ``scheduled()``.
    (Lists indexed by the sensor, and a cached ``measured()``: the service asks once per loop
    iteration, thousands of times per wall second at --speedup max.)"""

    def __init__(self, seed: int, dt_us: int, noise: NoiseStd, origin_alt_m: float = 0.0, gravity_m_s2: float = 9.81):
        self.set_noise(noise)
        self.origin_alt_m = origin_alt_m
        self.gravity_m_s2 = gravity_m_s2
        self.period_us = [max(dt_us, int(round(1e6 / RATE_HZ[s] / dt_us)) * dt_us) for s in Sensor]
        #: the instants the truth is needed at are multiples of this (the kernel logs them)
        self.grid_us = math.gcd(*self.period_us)
        self._rng = [np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, int(s) + 1]))) for s in Sensor]
        self._drawn = [-1] * len(Sensor)  # index of the last block drawn from each stream
        self._index = [-1] * len(Sensor)  # index of the latest sample taken
        self._sample: list[tuple] = [()] * len(Sensor)
        self._measured: Measured | None = None
        self._next = [0] * len(Sensor)  # each sensor's next instant
        #: the earliest instant a sample is due (nothing to do before it)
        self.next_due_us = 0

    # ------------------------------------------------------------------ schedule
    def due(self, t_us: int) -> list[tuple[int, int]]:
        """(sensor, instant) for every sensor whose latest instant <= t_us has not been sampled."""
        if t_us < self.next_due_us:
            return []
        out = []
        for i in _SENSORS:
            period = self.period_us[i]
            k = t_us // period
            if k > self._index[i]:
                out.append((i, k * period))
        return out

    def take(self, i: int, truth: Truth) -> None:
        """Sample sensor ``i`` (a Sensor) at ``truth.t_us`` (an instant ``due`` named)."""
        period = self.period_us[i]
        k = truth.t_us // period
        n = self._noise(i, k)
        self._index[i] = k
        self._next[i] = (k + 1) * period
        self._measured = None
        if i == 0:  # Sensor.IMU
            acc = (0.0, 0.0, self.gravity_m_s2) if truth.on_ground else truth.specific_force_flu_m_s2
            sa, sg = self.noise.accel_m_s2, self.noise.gyro_rad_s
            w = truth.omega_flu_rad_s
            self._sample[i] = (truth.t_us, (acc[0] + sa * n[0], acc[1] + sa * n[1], acc[2] + sa * n[2]),
                               (w[0] + sg * n[3], w[1] + sg * n[4], w[2] + sg * n[5]))
        elif i == 1:  # Sensor.GNSS
            p, sd = truth.position_enu_m, self.noise.gnss_m
            self._sample[i] = (truth.t_us, (p[0] + sd * n[0], p[1] + sd * n[1], p[2] + sd * n[2]),
                               truth.velocity_enu_m_s)
        elif i == 2:  # Sensor.BARO
            alt = self.origin_alt_m + truth.position_enu_m[2]
            p = isa_pressure_hpa(alt) + self.noise.baro_hpa * n[0]
            self._sample[i] = (truth.t_us, p, isa_altitude_m(p), ISA_T0_C - ISA_LAPSE_K_M * alt)
        else:  # Sensor.MAG
            m = frames.world_to_body(truth.quat_enu_flu, MAG_ENU_GAUSS)
            sd = self.noise.mag_gauss
            self._sample[i] = (truth.t_us, (m[0] + sd * n[0], m[1] + sd * n[1], m[2] + sd * n[2]))

    def scheduled(self) -> None:
        """After the samples ``due`` named are taken: when the next one is due."""
        self.next_due_us = min(self._next)

    def _noise(self, i: int, k: int):
        """Block k of sensor i's stream (zeros, and nothing drawn, while its noise is off)."""
        dim = NOISE_DIM[i]
        if not self._on[i]:
            return _ZEROS
        skip = k - self._drawn[i]
        if skip <= 0:  # the same instant again (cannot happen: due() names each index once)
            raise ValueError(f"{Sensor(i).name} sample {k} was already drawn")
        self._drawn[i] = k
        return self._rng[i].standard_normal(dim * skip)[-dim:].tolist()

    def set_noise(self, noise: NoiseStd) -> None:
        """New standard deviations (a parameter change); the streams keep their place."""
        self.noise = noise
        self._on = [noise.accel_m_s2 > 0 or noise.gyro_rad_s > 0, noise.gnss_m > 0, noise.baro_hpa > 0,
                    noise.mag_gauss > 0]

    # ------------------------------------------------------------------ output
    def measured(self) -> Measured:
        if self._measured is None:
            imu, gnss, baro, mag = self._sample
            self._measured = Measured(imu[0], imu[1], imu[2], gnss[0], gnss[1], gnss[2], baro[0], baro[1], baro[2],
                                      baro[3], mag[0], mag[1])
        return self._measured


_ZEROS = (0.0,) * 6
