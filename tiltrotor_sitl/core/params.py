"""Parameters: frozen dataclasses that carry their units in their field names.

Defaults reproduce the paper's vehicle (docs/model.md §1, from the first author's
Simulink model) and leave every effect the paper does not model switched off
(docs/model.md §2), so that a default run *is* the paper's simulation.

Every dataclass validates itself in ``__post_init__`` and raises
:class:`~tiltrotor_sitl.errors.ConfigError`, naming the key and the reason.  TOML files
whose tables mirror the dataclasses (``[vehicle]``, ``[plant]``, ``[limits]``,
``[controller]``, ``[simulation]``) are read by :mod:`.config`, the one config loader.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError


def _finite(key: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(key, f"must be finite, got {value!r}")
    return float(value)


def _positive(key: str, value: float) -> float:
    v = _finite(key, value)
    if v <= 0.0:
        raise ConfigError(key, f"must be > 0, got {v!r}")
    return v


def _non_negative(key: str, value: float) -> float:
    v = _finite(key, value)
    if v < 0.0:
        raise ConfigError(key, f"must be >= 0, got {v!r}")
    return v


def _vector(key: str, value: Any, n: int) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(key, f"must be a list of {n} numbers, got {value!r}")
    return tuple(_finite(f"{key}[{i}]", v) for i, v in enumerate(value))


def _bool(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(key, f"must be true or false, got {value!r}")
    return value


@dataclass(frozen=True)
class VehicleParams:
    """Rigid body and rotor coefficients [author's simulator; K_f, K_m also paper eq. 2/4]."""

    mass_kg: float = 0.429
    arm_length_m: float = 0.1785
    gravity_m_s2: float = 9.8
    #: diagonal of I_B in the body frame (x forward, y left, z up)
    inertia_kg_m2: tuple[float, float, float] = (2.237568e-3, 2.985236e-3, 4.80374e-3)
    #: thrust coefficient: |thrust| = K_f * varpi^2
    k_f_N_s2_rad2: float = 8.048e-6
    #: drag-torque coefficient: |torque| = K_m * varpi^2
    k_m_N_m_s2_rad2: float = 2.423e-7
    #: spin sign that gives upward thrust with alpha = 0 (docs/model.md §2):
    #: varpi1, varpi3 < 0 and varpi2, varpi4 > 0.
    spin_signs: tuple[int, int, int, int] = (-1, 1, -1, 1)

    def __post_init__(self) -> None:
        _positive("vehicle.mass_kg", self.mass_kg)
        _positive("vehicle.arm_length_m", self.arm_length_m)
        _positive("vehicle.gravity_m_s2", self.gravity_m_s2)
        inertia = _vector("vehicle.inertia_kg_m2", self.inertia_kg_m2, 3)
        for i, v in enumerate(inertia):
            _positive(f"vehicle.inertia_kg_m2[{i}]", v)
        object.__setattr__(self, "inertia_kg_m2", inertia)
        _positive("vehicle.k_f_N_s2_rad2", self.k_f_N_s2_rad2)
        _positive("vehicle.k_m_N_m_s2_rad2", self.k_m_N_m_s2_rad2)
        signs = tuple(self.spin_signs)
        if len(signs) != 4 or any(s not in (-1, 1) for s in signs):
            raise ConfigError("vehicle.spin_signs", f"must be four values of -1 or 1, got {self.spin_signs!r}")
        object.__setattr__(self, "spin_signs", signs)

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        """sqrt(m g / (4 K_f)) with alpha = 0 [derived]: 361.4 rad/s for the defaults."""
        return math.sqrt(self.mass_kg * self.gravity_m_s2 / (4.0 * self.k_f_N_s2_rad2))

    @property
    def gamma_rad(self) -> float:
        """gamma = atan(K_m / (K_f L)) [docs/model.md §4]: 0.16709 rad for the defaults."""
        return math.atan(self.k_m_N_m_s2_rad2 / (self.k_f_N_s2_rad2 * self.arm_length_m))


@dataclass(frozen=True)
class PlantOptions:
    """Effects beyond the paper [ours].  All off by default, so the defaults are eqs. 1-4."""

    #: include the gyroscopic term -omega x (I omega) in eq. 3
    gyroscopic: bool = False
    #: first-order rotor-speed lag; 0 means the rotors follow the command instantly
    rotor_time_constant_s: float = 0.0
    #: first-order tilt-servo lag; 0 means the tilts follow the gait exactly
    tilt_time_constant_s: float = 0.0
    #: tilt-servo slew-rate limit (used only with a servo lag); inf means none
    tilt_rate_max_rad_s: float = math.inf
    #: linear body drag: F = -c (v - v_wind), in the world frame
    drag_N_s_m: float = 0.0
    #: constant wind, world frame (ENU, Z up); acts through the drag term only
    wind_enu_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: a ground plane at Z = 0 that the vehicle cannot pass through
    ground: bool = False

    def __post_init__(self) -> None:
        _bool("plant.gyroscopic", self.gyroscopic)
        _non_negative("plant.rotor_time_constant_s", self.rotor_time_constant_s)
        _non_negative("plant.tilt_time_constant_s", self.tilt_time_constant_s)
        if isinstance(self.tilt_rate_max_rad_s, bool) or not isinstance(self.tilt_rate_max_rad_s, (int, float)) \
                or math.isnan(self.tilt_rate_max_rad_s) or self.tilt_rate_max_rad_s <= 0:
            raise ConfigError("plant.tilt_rate_max_rad_s", f"must be > 0 (or inf), got {self.tilt_rate_max_rad_s!r}")
        _non_negative("plant.drag_N_s_m", self.drag_N_s_m)
        object.__setattr__(self, "wind_enu_m_s", _vector("plant.wind_enu_m_s", self.wind_enu_m_s, 3))
        _bool("plant.ground", self.ground)


@dataclass(frozen=True)
class LimitParams:
    """Input limits: the paper's "non-zero saturation" [paper §4.1; numbers ours, docs/model.md §3]."""

    rotor_speed_min_rad_s: float = 100.0
    rotor_speed_max_rad_s: float = 600.0
    #: beyond the paper: let each rotor reverse its spin (then |varpi| <= max, no minimum)
    reversible_motors: bool = False
    #: tilt range a gait may ask for.  Red gaits turn rotors 3 and 4 over (alpha ~ pi),
    #: so the default admits continuous-rotation tilt servos up to 1.25 pi.
    tilt_min_rad: float = -1.25 * math.pi
    tilt_max_rad: float = 1.25 * math.pi

    def __post_init__(self) -> None:
        lo = _non_negative("limits.rotor_speed_min_rad_s", self.rotor_speed_min_rad_s)
        hi = _positive("limits.rotor_speed_max_rad_s", self.rotor_speed_max_rad_s)
        if hi <= lo:
            raise ConfigError("limits.rotor_speed_max_rad_s", f"must exceed rotor_speed_min_rad_s ({lo}), got {hi}")
        _bool("limits.reversible_motors", self.reversible_motors)
        tlo = _finite("limits.tilt_min_rad", self.tilt_min_rad)
        thi = _finite("limits.tilt_max_rad", self.tilt_max_rad)
        if thi <= tlo:
            raise ConfigError("limits.tilt_max_rad", f"must exceed tilt_min_rad ({tlo}), got {thi}")


@dataclass(frozen=True)
class ControllerGains:
    """Feedback-linearization and outer-loop gains [ours, tuned; docs/model.md §3, §6].

    The author's quadrotor paper used K_p = K_d = 10 on every FL channel.  That
    inner loop has a slow pole at -1.1 rad/s, which leaves no room for an outer
    position loop stiff enough to hold the circle within centimetres when the
    reference acceleration is not fed forward.  We therefore place the attitude
    channels at omega_n = 10 rad/s, zeta = 1 (K_p = 100, K_d = 20) and the
    position loop at omega_n = 2 rad/s, zeta = 1 (K_p = 4, K_d = 4): the outer
    loop is five times slower than the inner one.  Z is driven by the outer
    loop's a_d,z (docs/model.md §6) and has its own K_p, K_d.
    """

    kp_attitude_1_s2: tuple[float, float, float] = (100.0, 100.0, 25.0)
    kd_attitude_1_s: tuple[float, float, float] = (20.0, 20.0, 10.0)
    kp_xy_1_s2: float = 4.0
    kd_xy_1_s: float = 4.0
    kp_z_1_s2: float = 16.0
    kd_z_1_s: float = 8.0
    #: the decoupler's roll/pitch references are clamped to this (and it says so)
    tilt_ref_max_rad: float = math.radians(35.0)
    #: feed the reference acceleration forward.  The paper does not (it feeds zero).
    feedforward_acceleration: bool = False
    #: feed the reference velocity forward (the paper does: "velocities of the reference ...")
    feedforward_velocity: bool = True
    #: |det Delta| / |det Delta_hover| below this ends the run as singular
    singular_det_ratio: float = 1e-3
    #: a position error beyond this ends the run as diverged
    divergence_error_m: float = 100.0

    def __post_init__(self) -> None:
        for name in ("kp_attitude_1_s2", "kd_attitude_1_s"):
            vec = _vector(f"controller.{name}", getattr(self, name), 3)
            for i, v in enumerate(vec):
                _positive(f"controller.{name}[{i}]", v)
            object.__setattr__(self, name, vec)
        for name in ("kp_xy_1_s2", "kd_xy_1_s", "kp_z_1_s2", "kd_z_1_s"):
            _positive(f"controller.{name}", getattr(self, name))
        t = _positive("controller.tilt_ref_max_rad", self.tilt_ref_max_rad)
        if t >= math.pi / 2:
            raise ConfigError("controller.tilt_ref_max_rad", f"must be < pi/2, got {t}")
        _bool("controller.feedforward_acceleration", self.feedforward_acceleration)
        _bool("controller.feedforward_velocity", self.feedforward_velocity)
        r = _positive("controller.singular_det_ratio", self.singular_det_ratio)
        if r >= 1.0:
            raise ConfigError("controller.singular_det_ratio", f"must be < 1, got {r}")
        _positive("controller.divergence_error_m", self.divergence_error_m)


@dataclass(frozen=True)
class SimulationParams:
    """The clock and the paper's initial condition."""

    #: physics (and control) rate; the step is 1e6 / rate microseconds, an integer
    physics_rate_hz: float = 1000.0
    #: initial |varpi| of every rotor: too little to hold the weight (361.4 rad/s) [paper §4.1]
    initial_rotor_speed_rad_s: float = 300.0
    #: initial position, world frame ENU (Z up)
    initial_position_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: initial yaw, world ENU, about +Z
    initial_yaw_rad: float = 0.0
    #: initial roll and pitch (ZYX Euler angles of the body FLU in world ENU; the paper starts
    #: level): the robustness sweeps start a gait from a tilted attitude (docs/model.md §7)
    initial_roll_rad: float = 0.0
    initial_pitch_rad: float = 0.0
    #: initial body rates, FLU
    initial_omega_flu_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: seed of the sensor-noise generator (the only randomness in the core)
    seed: int = 0
    #: standard deviations of the simulated sensors (0 = noiseless); rates and models: sensors.py
    accel_noise_m_s2: float = 0.0
    gyro_noise_rad_s: float = 0.0
    gps_noise_m: float = 0.0
    baro_noise_hpa: float = 0.0
    mag_noise_gauss: float = 0.0

    def __post_init__(self) -> None:
        rate = _positive("simulation.physics_rate_hz", self.physics_rate_hz)
        step = 1e6 / rate
        if abs(step - round(step)) > 1e-9 or round(step) < 1:
            raise ConfigError("simulation.physics_rate_hz",
                              f"must give a whole number of microseconds per step, got {rate} Hz ({step} us)")
        _non_negative("simulation.initial_rotor_speed_rad_s", self.initial_rotor_speed_rad_s)
        object.__setattr__(self, "initial_position_enu_m",
                           _vector("simulation.initial_position_enu_m", self.initial_position_enu_m, 3))
        _finite("simulation.initial_yaw_rad", self.initial_yaw_rad)
        for name in ("initial_roll_rad", "initial_pitch_rad"):
            a = _finite(f"simulation.{name}", getattr(self, name))
            if abs(a) >= math.pi / 2:  # the Euler chart of docs/model.md §7 ends at +-90 deg
                raise ConfigError(f"simulation.{name}", f"must be within (-pi/2, pi/2), got {a!r}")
        object.__setattr__(self, "initial_omega_flu_rad_s",
                           _vector("simulation.initial_omega_flu_rad_s", self.initial_omega_flu_rad_s, 3))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError("simulation.seed", f"must be a non-negative integer, got {self.seed!r}")
        for name in ("accel_noise_m_s2", "gyro_noise_rad_s", "gps_noise_m", "baro_noise_hpa", "mag_noise_gauss"):
            _non_negative(f"simulation.{name}", getattr(self, name))

    @property
    def dt_us(self) -> int:
        return int(round(1e6 / self.physics_rate_hz))


@dataclass(frozen=True)
class SimConfig:
    """Everything the core needs.  ``gait`` is the name of a built-in gait, or a
    ``gait.GaitSpec`` (a TOML ``[gait]`` table builds one; see gait.gait_from_mapping)."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    plant: PlantOptions = field(default_factory=PlantOptions)
    limits: LimitParams = field(default_factory=LimitParams)
    controller: ControllerGains = field(default_factory=ControllerGains)
    simulation: SimulationParams = field(default_factory=SimulationParams)
    gait: Any = "gait1"

    def __post_init__(self) -> None:
        # RK4 integrates a first-order lag stably only for h / tau < 2.785, and damps it without
        # overshoot only for h / tau < ~1.6: a lag under half the physics step is refused here
        # rather than left to blow up in flight (the kernel would end it NONFINITE) [ours]
        half_step_s = 0.5 * self.simulation.dt_us * 1e-6
        for name in ("rotor_time_constant_s", "tilt_time_constant_s"):
            tau = getattr(self.plant, name)
            if 0.0 < tau < half_step_s:
                raise ConfigError(f"plant.{name}", f"must be 0 (instant) or at least half the physics step "
                                  f"({half_step_s:g} s), which RK4 can integrate; got {tau!r}")

    def replace(self, **changes: Any) -> "SimConfig":
        return dataclasses.replace(self, **changes)
