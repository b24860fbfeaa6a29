"""The MAVLink parameter table: every vehicle, limit, gain, gait and failsafe setting.

Names follow PX4's style (upper case, a module prefix, <= 16 characters).  Settings PX4
has keep PX4's names (COM_OF_LOSS_T, MPC_XY_CRUISE, ...); settings of this vehicle's
core carry the prefix ``TR_`` (tilt-rotor).  Each parameter maps to one field of the
frozen dataclasses (params.SimConfig, flight.FlightParams), so a set is validated by the
dataclass itself: a bad value raises ConfigError naming the parameter, and nothing
changes.

Types: integer settings (booleans, spin signs, the gait) are MAV_PARAM_TYPE_INT32 and
REAL32 otherwise.  On the wire INT32 values use PX4's *bytewise* encoding (the int's
four bytes in the float field, AUTOPILOT_VERSION says PARAM_ENCODE_BYTEWISE); see
:func:`encode_wire` / :func:`decode_wire`.  A PARAM_SET that declares REAL32 for an
integer parameter is read as a float and must be integral.

Not parameters: ``plant.ground`` (the service always flies over the ground plane),
the initial state (the vehicle starts landed at home: ``--home``), and the physics rate
and seed, which are read-only (they cannot change while the simulation runs).
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass
from typing import Any, Callable

from ..core import frames
from ..flight.params import FlightParams
from ..core.gait import BUILTIN_GAITS, check_gait, get_gait
from ..core.params import SimConfig
from ..errors import ConfigError, GaitError

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
#: the gaits by parameter value (TR_GAIT), in a fixed order
GAIT_NAMES: tuple[str, ...] = tuple(sorted(BUILTIN_GAITS))


@dataclass(frozen=True)
class Settings:
    """Everything a parameter can change."""

    sim: SimConfig
    flight: FlightParams


@dataclass(frozen=True)
class ParamDef:
    name: str
    is_int: bool
    get: Callable[[Settings], float]
    put: Callable[[Settings, float], Settings]
    description: str
    unit: str = ""
    read_only: bool = False

    @property
    def mav_type(self) -> int:
        return MAV_PARAM_TYPE_INT32 if self.is_int else MAV_PARAM_TYPE_REAL32


# ---------------------------------------------------------------- helpers building ParamDefs
def _replace_sim(s: Settings, section: str, **changes: Any) -> Settings:
    sec = dataclasses.replace(getattr(s.sim, section), **changes)
    return dataclasses.replace(s, sim=dataclasses.replace(s.sim, **{section: sec}))


def _sim_field(name, section, fld, desc, unit="", index=None, kind=float, read_only=False) -> ParamDef:
    def get(s: Settings) -> float:
        v = getattr(getattr(s.sim, section), fld)
        return float(v[index] if index is not None else v)

    def put(s: Settings, value: float) -> Settings:
        v = _convert(name, value, kind)
        if index is not None:
            vec = list(getattr(getattr(s.sim, section), fld))
            vec[index] = v
            v = tuple(vec)
        return _replace_sim(s, section, **{fld: v})

    return ParamDef(name, kind in (int, bool), get, put, desc, unit, read_only)


def _flight_field(name, fld, desc, unit="", scale=1.0, kind: type = float) -> ParamDef:
    """``scale`` converts the parameter's unit to the field's (e.g. deg/s -> rad/s); ``kind``
    int: an INT32 parameter (scale 1)."""
    def get(s: Settings) -> float:
        return getattr(s.flight, fld) / scale

    def put(s: Settings, value: float) -> Settings:
        v = _convert(name, value, kind)
        return dataclasses.replace(s, flight=dataclasses.replace(s.flight, **{fld: v * scale if kind is float else v}))

    return ParamDef(name, kind is int, get, put, desc, unit)


def _convert(name: str, value: float, kind: type) -> Any:
    if not math.isfinite(value):
        raise ConfigError(name, f"must be finite, got {value!r}")
    if kind is float:
        return float(value)
    if value != int(value):
        raise ConfigError(name, f"must be an integer, got {value!r}")
    if kind is bool:
        if value not in (0, 1):
            raise ConfigError(name, f"must be 0 or 1, got {value:g}")
        return bool(value)
    return int(value)


def _wind(name: str, axis: int) -> ParamDef:
    """Wind in NED (as every MAVLink quantity); the core keeps it in ENU."""
    def get(s: Settings) -> float:
        return float(frames.enu_to_ned(s.sim.plant.wind_enu_m_s)[axis])

    def put(s: Settings, value: float) -> Settings:
        ned = list(frames.enu_to_ned(s.sim.plant.wind_enu_m_s))
        ned[axis] = _convert(name, value, float)
        return _replace_sim(s, "plant", wind_enu_m_s=frames.ned_to_enu(ned))

    return ParamDef(name, False, get, put, f"constant wind, {'NED'[axis]} component (acts through TR_DRAG)", "m/s")


def _tilt_rate() -> ParamDef:
    def get(s: Settings) -> float:
        v = s.sim.plant.tilt_rate_max_rad_s
        return 0.0 if math.isinf(v) else float(v)

    def put(s: Settings, value: float) -> Settings:
        v = _convert("TR_TILT_RATE", value, float)
        return _replace_sim(s, "plant", tilt_rate_max_rad_s=math.inf if v == 0.0 else v)

    return ParamDef("TR_TILT_RATE", False, get, put, "tilt-servo slew-rate limit (with TR_TILT_TAU); 0 = none",
                    "rad/s")


def _gait() -> ParamDef:
    def get(s: Settings) -> float:
        return float(GAIT_NAMES.index(s.sim.gait)) if s.sim.gait in GAIT_NAMES else -1.0

    def put(s: Settings, value: float) -> Settings:
        i = _convert("TR_GAIT", value, int)
        if not 0 <= i < len(GAIT_NAMES):
            raise ConfigError("TR_GAIT", f"must be 0..{len(GAIT_NAMES) - 1} "
                              f"({', '.join(f'{k}={n}' for k, n in enumerate(GAIT_NAMES))}), got {i}")
        cfg = dataclasses.replace(s.sim, gait=GAIT_NAMES[i])
        try:
            check_gait(get_gait(cfg.gait), cfg)
        except GaitError as exc:
            raise ConfigError("TR_GAIT", str(exc)) from None
        return dataclasses.replace(s, sim=cfg)

    return ParamDef("TR_GAIT", True, get, put,
                    "gait: " + ", ".join(f"{k}={n}" for k, n in enumerate(GAIT_NAMES)) + " (only while disarmed)")


def _build_table() -> list[ParamDef]:
    v, pl, lim, c, sim = "vehicle", "plant", "limits", "controller", "simulation"
    t = [
        # ---- vehicle [docs/model.md §1]
        _sim_field("TR_MASS", v, "mass_kg", "vehicle mass", "kg"),
        _sim_field("TR_ARM_LEN", v, "arm_length_m", "arm length L (centre to rotor)", "m"),
        _sim_field("TR_GRAVITY", v, "gravity_m_s2", "gravity", "m/s^2"),
        _sim_field("TR_IXX", v, "inertia_kg_m2", "inertia about body x (FLU)", "kg m^2", 0),
        _sim_field("TR_IYY", v, "inertia_kg_m2", "inertia about body y (FLU)", "kg m^2", 1),
        _sim_field("TR_IZZ", v, "inertia_kg_m2", "inertia about body z (FLU)", "kg m^2", 2),
        _sim_field("TR_KF", v, "k_f_N_s2_rad2", "thrust coefficient K_f (thrust = K_f w^2)", "N s^2/rad^2"),
        _sim_field("TR_KM", v, "k_m_N_m_s2_rad2", "drag-torque coefficient K_m", "N m s^2/rad^2"),
        *[_sim_field(f"TR_SPIN{i + 1}", v, "spin_signs", f"spin sign of rotor {i + 1} (-1 or 1)", "", i, int)
          for i in range(4)],
        # ---- plant options
        _sim_field("TR_GYRO", pl, "gyroscopic", "include the gyroscopic term in eq. 3 (0/1)", "", kind=bool),
        _sim_field("TR_ROTOR_TAU", pl, "rotor_time_constant_s", "rotor-speed lag (0 = instant)", "s"),
        _sim_field("TR_TILT_TAU", pl, "tilt_time_constant_s", "tilt-servo lag (0 = exact gait)", "s"),
        _tilt_rate(),
        _sim_field("TR_DRAG", pl, "drag_N_s_m", "linear body drag coefficient", "N s/m"),
        _wind("TR_WIND_N", 0), _wind("TR_WIND_E", 1), _wind("TR_WIND_D", 2),
        # ---- limits: the non-zero saturation [paper §4.1]
        _sim_field("TR_W_MIN", lim, "rotor_speed_min_rad_s", "minimum rotor speed |w| (sign-fixed)", "rad/s"),
        _sim_field("TR_W_MAX", lim, "rotor_speed_max_rad_s", "maximum rotor speed |w|", "rad/s"),
        _sim_field("TR_REVERSIBLE", lim, "reversible_motors", "rotors may reverse their spin (0/1)", "", kind=bool),
        _sim_field("TR_TILT_MIN", lim, "tilt_min_rad", "lowest tilt a gait may ask for", "rad"),
        _sim_field("TR_TILT_MAX", lim, "tilt_max_rad", "highest tilt a gait may ask for", "rad"),
        # ---- controller gains [docs/model.md §3, §6]
        _sim_field("TR_KP_ROLL", c, "kp_attitude_1_s2", "FL roll K_p", "1/s^2", 0),
        _sim_field("TR_KP_PITCH", c, "kp_attitude_1_s2", "FL pitch K_p", "1/s^2", 1),
        _sim_field("TR_KP_YAW", c, "kp_attitude_1_s2", "FL yaw K_p", "1/s^2", 2),
        _sim_field("TR_KD_ROLL", c, "kd_attitude_1_s", "FL roll K_d", "1/s", 0),
        _sim_field("TR_KD_PITCH", c, "kd_attitude_1_s", "FL pitch K_d", "1/s", 1),
        _sim_field("TR_KD_YAW", c, "kd_attitude_1_s", "FL yaw K_d", "1/s", 2),
        _sim_field("TR_KP_XY", c, "kp_xy_1_s2", "outer loop horizontal K_p", "1/s^2"),
        _sim_field("TR_KD_XY", c, "kd_xy_1_s", "outer loop horizontal K_d", "1/s"),
        _sim_field("TR_KP_Z", c, "kp_z_1_s2", "outer loop vertical K_p", "1/s^2"),
        _sim_field("TR_KD_Z", c, "kd_z_1_s", "outer loop vertical K_d", "1/s"),
        _sim_field("TR_TILT_REF_MAX", c, "tilt_ref_max_rad", "decoupler roll/pitch reference clamp", "rad"),
        _sim_field("TR_FF_ACC", c, "feedforward_acceleration", "feed the reference acceleration forward (0/1)",
                   "", kind=bool),
        _sim_field("TR_FF_VEL", c, "feedforward_velocity", "feed the reference velocity forward (0/1)",
                   "", kind=bool),
        _sim_field("TR_SING_RATIO", c, "singular_det_ratio", "|det D|/|det D_hover| below this ends the flight "
                   "(crash)", ""),
        _sim_field("TR_DIVERGE_M", c, "divergence_error_m", "position error that ends the flight (crash)", "m"),
        # ---- gait
        _gait(),
        # ---- simulated sensors
        _sim_field("TR_ACC_NOISE", sim, "accel_noise_m_s2", "accelerometer noise (std dev)", "m/s^2"),
        _sim_field("TR_GYR_NOISE", sim, "gyro_noise_rad_s", "gyroscope noise (std dev)", "rad/s"),
        _sim_field("TR_GPS_NOISE", sim, "gps_noise_m", "GNSS position noise (std dev)", "m"),
        _sim_field("TR_BARO_NOISE", sim, "baro_noise_hpa", "barometer pressure noise (std dev)", "hPa"),
        _sim_field("TR_MAG_NOISE", sim, "mag_noise_gauss", "magnetometer noise (std dev)", "gauss"),
        _sim_field("TR_PHYS_RATE", sim, "physics_rate_hz", "physics and control rate (read-only)", "Hz",
                   read_only=True),
        _sim_field("TR_SEED", sim, "seed", "sensor-noise seed (read-only)", "", kind=int, read_only=True),
        # ---- flight logic, failsafes (PX4 names)
        _flight_field("COM_OF_LOSS_T", "offboard_loss_timeout_s", "offboard setpoint loss timeout", "s"),
        _flight_field("COM_RC_LOSS_T", "rc_loss_timeout_s", "manual control (MANUAL_CONTROL) loss timeout", "s"),
        _flight_field("NAV_RCL_ACT", "rc_loss_action", "manual control loss action: 1 hold, 2 return, 3 land",
                      "", kind=int),
        _flight_field("MPC_VEL_MANUAL", "vel_manual_m_s", "POSCTL: horizontal speed at full stick", "m/s"),
        _flight_field("MPC_MAN_Y_MAX", "man_yaw_rate_rad_s", "POSCTL/ALTCTL: yaw rate at full stick", "deg/s",
                      scale=math.pi / 180.0),
        _flight_field("MPC_MAN_TILT_MAX", "man_tilt_max_rad", "ALTCTL: tilt at full stick", "deg",
                      scale=math.pi / 180.0),
        _flight_field("MC_ORBIT_RAD_MAX", "orbit_radius_max_m", "largest orbit radius", "m"),
        _flight_field("COM_FAIL_ACT_T", "failsafe_action_delay_s", "hold before a failsafe lands", "s"),
        _flight_field("COM_DISARM_LAND", "disarm_after_land_s", "auto-disarm after landing (0 = off)", "s"),
        _flight_field("COM_DISARM_PRFLT", "disarm_preflight_s", "auto-disarm without takeoff (0 = off)", "s"),
        _flight_field("MIS_TAKEOFF_ALT", "takeoff_alt_m", "default takeoff altitude", "m"),
        _flight_field("MPC_TKO_SPEED", "takeoff_speed_m_s", "takeoff climb rate", "m/s"),
        _flight_field("MPC_LAND_SPEED", "land_speed_m_s", "landing descent rate", "m/s"),
        _flight_field("MPC_XY_CRUISE", "cruise_speed_m_s", "horizontal speed of auto modes", "m/s"),
        _flight_field("MPC_Z_V_AUTO_UP", "auto_up_speed_m_s", "climb rate of auto modes", "m/s"),
        _flight_field("MPC_Z_V_AUTO_DN", "auto_down_speed_m_s", "descent rate of auto modes", "m/s"),
        _flight_field("MPC_ACC_HOR", "acc_hor_m_s2", "horizontal acceleration of auto modes", "m/s^2"),
        _flight_field("MPC_ACC_UP_MAX", "acc_up_m_s2", "upward acceleration of auto modes", "m/s^2"),
        _flight_field("MPC_ACC_DOWN_MAX", "acc_down_m_s2", "downward acceleration of auto modes", "m/s^2"),
        _flight_field("MPC_XY_VEL_MAX", "xy_vel_max_m_s", "setpoint limit: horizontal speed", "m/s"),
        _flight_field("MPC_Z_VEL_MAX_UP", "z_vel_max_up_m_s", "setpoint limit: climb rate", "m/s"),
        _flight_field("MPC_Z_VEL_MAX_DN", "z_vel_max_down_m_s", "setpoint limit: descent rate", "m/s"),
        _flight_field("MPC_ACC_HOR_MAX", "acc_max_m_s2", "setpoint limit: acceleration", "m/s^2"),
        _flight_field("MPC_JERK_AUTO", "jerk_auto_m_s3", "jerk limit of auto-mode lines", "m/s^3"),
        _flight_field("MPC_JERK_MAX", "jerk_max_m_s3", "jerk limit of offboard position lines", "m/s^3"),
        _flight_field("MPC_TILTMAX_AIR", "tilt_max_air_rad", "largest tilt; beyond it on contact is a crash", "deg",
                      scale=math.pi / 180.0),
        _flight_field("TR_CRASH_SPEED", "crash_speed_m_s", "a touchdown faster than this is a crash", "m/s"),
        _flight_field("MC_YAWRATE_MAX", "yaw_rate_max_rad_s", "setpoint limit: yaw rate", "deg/s",
                      scale=math.pi / 180.0),
        _flight_field("MPC_YAWRAUTO_MAX", "auto_yaw_rate_rad_s", "yaw rate of auto modes", "deg/s",
                      scale=math.pi / 180.0),
        _flight_field("NAV_ACC_RAD", "acceptance_radius_m", "waypoint acceptance radius", "m"),
        _flight_field("RTL_RETURN_ALT", "rtl_return_alt_m", "RTL return altitude", "m"),
        _flight_field("GF_MAX_HOR_DIST", "max_horizontal_m", "geofence: distance from home (0 = off)", "m"),
        _flight_field("GF_MAX_VER_DIST", "max_altitude_m", "geofence: height above home (0 = off)", "m"),
        _flight_field("GF_ACTION", "geofence_action", "geofence breach: 0 none, 1 warn, 2 hold, 3 RTL, "
                      "4 terminate, 5 land", kind=int),
        _flight_field("TR_DET_WARN", "det_warn_ratio", "warn when |det D|/|det D_hover| falls below", ""),
    ]
    return t


TABLE: tuple[ParamDef, ...] = tuple(_build_table())
BY_NAME: dict[str, ParamDef] = {p.name: p for p in TABLE}
INDEX: dict[str, int] = {p.name: i for i, p in enumerate(TABLE)}


# ---------------------------------------------------------------- wire encoding
def encode_wire(defn: ParamDef, value: float) -> float:
    """The float that goes in PARAM_VALUE.param_value (bytewise for INT32)."""
    if defn.is_int:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_wire(defn: ParamDef, wire_value: float, wire_type: int) -> float:
    """The value a PARAM_SET means: INT32 types are bytewise, REAL32 is a float."""
    if wire_type in (1, 2, 3, 4, 5, 6):  # UINT8..INT32: bytewise
        fmt = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}[wire_type]
        raw = struct.pack("<f", wire_value)
        size = struct.calcsize(fmt)
        return float(struct.unpack(fmt, raw[:size])[0])
    return float(wire_value)


# ---------------------------------------------------------------- the table over a Settings
class ParamStore:
    """Parameter values over a :class:`Settings`, plus read-only service values (MAV_SYS_ID)."""

    def __init__(self, settings: Settings, system_id: int):
        self.settings = settings
        self.system_id = system_id
        self._defs = TABLE + (ParamDef("MAV_SYS_ID", True, lambda s: float(system_id), _read_only("MAV_SYS_ID"),
                                       "MAVLink system id (--instance N gives N+1; read-only)", read_only=True),)
        self._by_name = {p.name: p for p in self._defs}
        self.names: tuple[str, ...] = tuple(p.name for p in self._defs)

    def __len__(self) -> int:
        return len(self._defs)

    def definition(self, name: str) -> ParamDef | None:
        return self._by_name.get(name)

    def by_index(self, index: int) -> ParamDef | None:
        return self._defs[index] if 0 <= index < len(self._defs) else None

    def index(self, name: str) -> int:
        return self.names.index(name)

    def value(self, name: str) -> float:
        return self._by_name[name].get(self.settings)

    def as_dict(self) -> dict[str, float]:
        s = self.settings
        return {p.name: p.get(s) for p in self._defs}

    def with_value(self, name: str, value: float) -> Settings:
        """The settings with one parameter changed (validated); raises ConfigError and changes nothing."""
        p = self._by_name.get(name)
        if p is None:
            raise ConfigError(name, "unknown parameter")
        if p.read_only:
            raise ConfigError(name, "is read-only")
        return p.put(self.settings, value)


def _read_only(name: str):
    def put(s: Settings, value: float) -> Settings:
        raise ConfigError(name, "is read-only")
    return put


def check_names() -> list[str]:
    """Names that break PX4's rules (<= 16 characters, upper case, digits, underscore)."""
    bad = []
    for p in TABLE:
        if len(p.name) > 16 or not all(ch.isupper() or ch.isdigit() or ch == "_" for ch in p.name):
            bad.append(p.name)
    return bad
