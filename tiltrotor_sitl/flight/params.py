"""The flight logic's settings: PX4's parameter names and defaults where PX4 has them.

The ``[flight]`` section of a config file and the vehicle's parameter table
(service/param_table.py) both build a :class:`FlightParams`; every field is checked here once.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..core.params import _non_negative, _positive
from ..errors import ConfigError


@dataclass(frozen=True)
class FlightParams:
    """Flight-logic settings, PX4's names and defaults where PX4 has them (units in names)."""

    #: COM_OF_LOSS_T: offboard setpoint stream considered lost after this
    offboard_loss_timeout_s: float = 1.0
    #: COM_RC_LOSS_T: manual control (MANUAL_CONTROL, the only stick input here) lost after this
    rc_loss_timeout_s: float = 0.5
    #: NAV_RCL_ACT: what manual control loss does after the COM_FAIL_ACT_T hold (PX4's values:
    #: 1 hold, 2 return, 3 land; PX4's default 2); see flight/manual.py
    rc_loss_action: int = 2
    #: MPC_VEL_MANUAL: POSCTL horizontal speed at full stick; MPC_MAN_Y_MAX: yaw rate at full stick;
    #: MPC_MAN_TILT_MAX: ALTCTL tilt at full stick (PX4's defaults)
    vel_manual_m_s: float = 10.0
    man_yaw_rate_rad_s: float = math.radians(150.0)
    man_tilt_max_rad: float = math.radians(35.0)
    #: MC_ORBIT_RAD_MAX: the largest orbit radius (flight/orbit.py)
    orbit_radius_max_m: float = 1000.0
    #: COM_FAIL_ACT_T: hold this long after a failsafe triggers, then act (land)
    failsafe_action_delay_s: float = 5.0
    #: COM_DISARM_LAND: auto-disarm this long after landing (0 = never)
    disarm_after_land_s: float = 2.0
    #: COM_DISARM_PRFLT: auto-disarm when armed but not taken off for this long (0 = never)
    disarm_preflight_s: float = 10.0
    #: MIS_TAKEOFF_ALT: default takeoff altitude above home
    takeoff_alt_m: float = 2.5
    #: MPC_TKO_SPEED, MPC_LAND_SPEED
    takeoff_speed_m_s: float = 1.5
    land_speed_m_s: float = 0.7
    #: MPC_XY_CRUISE: horizontal speed of auto modes
    cruise_speed_m_s: float = 5.0
    #: MPC_Z_V_AUTO_UP / MPC_Z_V_AUTO_DN: vertical speeds of auto modes
    auto_up_speed_m_s: float = 3.0
    auto_down_speed_m_s: float = 1.5
    #: MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX: accelerations of auto modes
    acc_hor_m_s2: float = 3.0
    acc_up_m_s2: float = 4.0
    acc_down_m_s2: float = 3.0
    #: setpoint limits: MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN, MPC_ACC_HOR_MAX, MC_YAWRATE_MAX
    xy_vel_max_m_s: float = 12.0
    z_vel_max_up_m_s: float = 3.0
    z_vel_max_down_m_s: float = 1.5
    acc_max_m_s2: float = 5.0
    yaw_rate_max_rad_s: float = math.radians(200.0)
    #: MPC_YAWRAUTO_MAX: yaw rate of auto-mode heading changes
    auto_yaw_rate_rad_s: float = math.radians(45.0)
    #: NAV_ACC_RAD: waypoint acceptance radius
    acceptance_radius_m: float = 2.0
    #: RTL_RETURN_ALT: RTL climbs to at least this altitude above home
    rtl_return_alt_m: float = 10.0
    #: GF_MAX_HOR_DIST, GF_MAX_VER_DIST: targets beyond these are refused, and flying beyond them is
    #: a geofence breach (GF_ACTION); 0 = no limit, PX4's defaults (README "Geofence")
    max_horizontal_m: float = 0.0
    max_altitude_m: float = 0.0
    #: GF_ACTION: what a breach does, PX4's values (flight/geofence.py GeofenceAction: 0 none,
    #: 1 warning, 2 hold, 3 RTL, 4 flight termination, 5 land); PX4's default 2, hold
    geofence_action: int = 2
    #: MPC_JERK_AUTO, MPC_JERK_MAX: PX4's jerk limits of the lines the auto modes (AUTO) and offboard
    #: position targets (MAX) fly (profiles.line_profile); README "Offboard and auto limits"
    jerk_auto_m_s3: float = 4.0
    jerk_max_m_s3: float = 8.0
    #: MPC_TILTMAX_AIR: PX4's largest tilt in flight (also the crash tilt on contact, below)
    tilt_max_air_rad: float = math.radians(45.0)
    #: TR_CRASH_SPEED: a touchdown faster than this is a crash [ours]: twice MPC_Z_VEL_MAX_DN's default,
    #: so no legal setpoint (descent <= 1.5 m/s) crashes; free fall from 0.5 m already exceeds it
    crash_speed_m_s: float = 3.0
    #: TR_DET_WARN: warn when |det Delta| / |det Delta_hover| falls below this
    det_warn_ratio: float = 0.1

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "geofence_action":
                if v not in range(6):
                    raise ConfigError("flight.geofence_action", f"must be 0..5 (PX4's GF_ACTION), got {v!r}")
            elif f.name in ("disarm_after_land_s", "disarm_preflight_s", "max_horizontal_m", "max_altitude_m"):
                _non_negative(f"flight.{f.name}", v)
            else:
                _positive(f"flight.{f.name}", v)
        if self.rc_loss_action not in (1, 2, 3):
            raise ConfigError("flight.rc_loss_action", f"must be 1 (hold), 2 (return) or 3 (land) "
                                                       f"(NAV_RCL_ACT), got {self.rc_loss_action}")
        if self.det_warn_ratio >= 1.0:
            raise ConfigError("flight.det_warn_ratio", f"must be < 1, got {self.det_warn_ratio}")
        if 0 < self.max_altitude_m < self.takeoff_alt_m:
            raise ConfigError("flight.takeoff_alt_m", f"must not exceed max_altitude_m ({self.max_altitude_m})")
