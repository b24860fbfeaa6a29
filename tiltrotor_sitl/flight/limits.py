"""Limits and geofence, written once, in ENU: what the vehicle refuses to be asked.

Every check answers "" (within the limits) or the one-line reason, which the caller sends as
STATUSTEXT / COMMAND_ACK text / MISSION_ACK.  The geofence is PX4's cylinder around home
(GF_MAX_HOR_DIST, GF_MAX_VER_DIST; 0 = no limit, PX4's default) plus the ground (home altitude); setpoint rates and
accelerations are PX4's MPC_* setpoint limits.  The same geofence serves targets (takeoff,
reposition, mission items: every axis given) and offboard setpoints (NaN axes unused).
"""

from __future__ import annotations

import math

from .params import FlightParams
from .types import Setpoint


#: The envelope that holds with the geofence off (GF_* = 0, PX4's default): a target or setpoint
#: beyond it cannot be flown, so it is refused rather than handed to the core (which refuses
#: references beyond 1e12 m as non-physical, core/kernel.py).  1000 km: the local ENU frame about
#: home is a flat-earth frame (docs/model.md §1), meaningless at continental range; 100 km: above
#: any air a rotor can push on.
WORLD_HORIZONTAL_M = 1_000_000.0
WORLD_ALTITUDE_M = 100_000.0


def _or0(c: float) -> float:
    return 0.0 if math.isnan(c) else c


class Limits:
    """The configured limits (one :class:`FlightParams`); checks return "" or the reason."""

    def __init__(self, params: FlightParams, fence=None):
        self.params = params
        #: the uploaded zones (flight/geofence.Fence; None: none), checked for targets as PX4's
        #: mission feasibility check does
        self.fence = fence

    def geofence(self, position_enu_m, what: str = "target") -> str:
        """The geofence for a position (ENU, metres from home).  A NaN horizontal axis counts
        as 0 (an unused setpoint axis) and a NaN altitude is not checked."""
        x, y, z = position_enu_m
        prm = self.params
        horizontal_m = math.hypot(_or0(x), _or0(y))
        if 0 < prm.max_horizontal_m < horizontal_m:  # 0: no limit (PX4's default)
            return f"{what} {horizontal_m:.1f} m from home is beyond GF_MAX_HOR_DIST = {prm.max_horizontal_m:g} m"
        if horizontal_m > WORLD_HORIZONTAL_M:
            return f"{what} {horizontal_m:.3g} m from home is beyond the simulated world ({WORLD_HORIZONTAL_M:g} m)"
        if not math.isnan(z):
            alt = "target altitude" if what == "target" else "altitude"
            if z > WORLD_ALTITUDE_M:
                return f"{alt} {z:.3g} m is above the simulated world ({WORLD_ALTITUDE_M:g} m)"
            if 0 < prm.max_altitude_m < z:
                return f"{alt} {z:.1f} m is above GF_MAX_VER_DIST = {prm.max_altitude_m:g} m"
            if z < -1e-6:
                return f"{alt} {z:.2f} m is below the ground (home)"
        return ""

    def target(self, target_enu_m) -> str:
        """A point to fly to (takeoff, reposition, mission item): every axis finite and inside."""
        if not all(math.isfinite(c) for c in target_enu_m):
            return "target is not finite"
        why = self.geofence(target_enu_m)
        if not why and self.fence is not None:
            outside = self.fence.outside(target_enu_m[0], target_enu_m[1])
            why = f"target is {outside}" if outside else ""
        return why

    def setpoint(self, sp: Setpoint) -> str:
        """An offboard setpoint (ENU; NaN fields unused)."""
        prm = self.params
        pos, vel, acc = sp.position_enu_m, sp.velocity_enu_m_s, sp.acceleration_enu_m_s2
        used = [c for c in (*pos, *vel, *acc) if not math.isnan(c)]
        if not used:
            return "no position, velocity or acceleration field is used"
        if any(not math.isfinite(c) for c in used):
            return "a used field is infinite"
        if not all(math.isnan(c) for c in pos):
            why = self.geofence(pos, "position")
            if why:
                return why
        ve, vn, vu = (_or0(c) for c in vel)
        if math.hypot(ve, vn) > prm.xy_vel_max_m_s:
            return f"horizontal velocity {math.hypot(ve, vn):.2f} m/s beyond MPC_XY_VEL_MAX = {prm.xy_vel_max_m_s:g}"
        if vu > prm.z_vel_max_up_m_s:
            return f"climb rate {vu:.2f} m/s beyond MPC_Z_VEL_MAX_UP = {prm.z_vel_max_up_m_s:g}"
        if -vu > prm.z_vel_max_down_m_s:
            return f"descent rate {-vu:.2f} m/s beyond MPC_Z_VEL_MAX_DN = {prm.z_vel_max_down_m_s:g}"
        ae, an, au = (_or0(c) for c in acc)
        if math.sqrt(ae * ae + an * an + au * au) > prm.acc_max_m_s2:
            return f"acceleration beyond MPC_ACC_HOR_MAX = {prm.acc_max_m_s2:g} m/s^2"
        if math.isinf(sp.yaw_enu_rad):
            return "yaw is infinite"
        r = sp.yaw_rate_enu_rad_s
        if not math.isnan(r) and (not math.isfinite(r) or abs(r) > prm.yaw_rate_max_rad_s):
            return f"yaw rate beyond MC_YAWRATE_MAX = {math.degrees(prm.yaw_rate_max_rad_s):.0f} deg/s"
        return ""

    def speed(self, speed_m_s: float) -> str:
        """A horizontal speed request (DO_CHANGE_SPEED): in (0, MPC_XY_VEL_MAX]."""
        if not math.isfinite(speed_m_s) or speed_m_s <= 0 or speed_m_s > self.params.xy_vel_max_m_s:
            return f"{speed_m_s} m/s is not in (0, MPC_XY_VEL_MAX]"
        return ""
