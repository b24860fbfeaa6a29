"""The flight logic's manoeuvre commands: takeoff, land, RTL (climb, home, land), reposition and
change of speed.  Each checks its target against the limits and flies it with the reference
primitives (reference.py)."""

from __future__ import annotations

import math

from ..core.snapshot import Snapshot
from .geofence import nearest_safe_point
from .types import ACCEPTED, DENIED, INFO, WARNING, Activity, CommandResult, FlightMode, RtlStage

M = FlightMode


class ManeuversMixin:
    """A part of :class:`~tiltrotor_sitl.flight.logic.FlightLogic` (a mixin: it uses the logic's state)."""


    # ---------------------------------------------------------------- takeoff / land / rtl / reposition
    def takeoff(self, t_us: int, snap: Snapshot, altitude_m: float | None) -> CommandResult:
        """NAV_TAKEOFF: ``altitude_m`` above home (None: MIS_TAKEOFF_ALT)."""
        alt = self.params.takeoff_alt_m if altitude_m is None else altitude_m
        why = self.limits.target((snap.position_enu_m[0], snap.position_enu_m[1], alt))
        if why or alt < 0.5:
            return CommandResult(DENIED, f"Takeoff denied: {why or f'altitude {alt:.2f} m is below 0.5 m'}", WARNING)
        self._takeoff_target_m = alt
        self.mode = M.AUTO_TAKEOFF
        self.failsafe = ""
        self._say(INFO, f"Mode {M.AUTO_TAKEOFF} (to {alt:.1f} m)")
        if self.armed:
            self._start_takeoff(t_us, snap)
        return CommandResult(ACCEPTED)

    def _start_takeoff(self, t_us: int, snap: Snapshot, announce: bool = True) -> None:
        alt = self._takeoff_target_m if self._takeoff_target_m is not None else self.params.takeoff_alt_m
        x, y, z = snap.position_enu_m
        prm = self.params
        up = prm.takeoff_speed_m_s if self._on_ground else prm.auto_up_speed_m_s
        on_ground = self._on_ground
        self._goto(t_us, snap, (x, y, alt), Activity.TAKEOFF, vertical_speed=(up, prm.auto_down_speed_m_s))
        if on_ground and announce:
            self._say(INFO, f"Takeoff to {alt:.1f} m")

    def land(self, t_us: int, snap: Snapshot) -> CommandResult:
        if not self.armed or self._on_ground:
            self.mode = M.AUTO_LAND
            return CommandResult(ACCEPTED)
        self._enter_mode(t_us, snap, M.AUTO_LAND)
        return CommandResult(ACCEPTED)

    def rtl(self, t_us: int, snap: Snapshot) -> CommandResult:
        return self.set_mode(t_us, snap, M.AUTO_RTL)

    def _rtl(self, t_us: int, snap: Snapshot) -> None:
        """Climb to RTL_RETURN_ALT (if lower), fly home (or to the closest rally point) at that
        altitude, then land (flight/geofence.py nearest_safe_point)."""
        if self._on_ground:
            self._ground_idle(snap)
            return
        x, y, z = snap.position_enu_m
        alt = max(z, self.params.rtl_return_alt_m)
        self._rtl_stage = RtlStage.CLIMB
        self._goto(t_us, snap, (x, y, alt), Activity.RTL)

    def _rtl_tick(self, t_us: int, snap: Snapshot) -> None:
        plan = self._plan
        if plan is None or t_us < plan.t_end_us or self._activity is Activity.LAND:
            return
        if self._rtl_stage is RtlStage.CLIMB:
            # RTL_TYPE 0 (PX4's multicopter default): the closest of home and the rally points
            (e, n, _), self._rtl_rally = nearest_safe_point(snap.position_enu_m, self.rally_points_enu_m)
            self._rtl_stage = RtlStage.HOME
            self._goto(t_us, snap, (e, n, snap.position_enu_m[2]), Activity.RTL)
        elif self._rtl_stage is RtlStage.HOME:
            self._rtl_stage = RtlStage.LAND
            k = self._rtl_rally
            self._say(INFO, "RTL: landing at home" if k is None else f"RTL: landing at rally point {k}")
            self._land(t_us, snap)

    def reposition(self, t_us: int, snap: Snapshot, target_enu, speed_m_s: float | None,
                   yaw_enu_rad: float | None) -> CommandResult:
        """DO_REPOSITION: fly to a point and hold there (mode AUTO.LOITER). NaN axes keep the current value."""
        if not self.armed or self._on_ground:
            return CommandResult(DENIED, "Reposition denied: not flying", WARNING)
        tgt = tuple(snap.position_enu_m[k] if not math.isfinite(target_enu[k]) else float(target_enu[k])
                    for k in range(3))
        why = self.limits.target(tgt)
        if why:
            return CommandResult(DENIED, f"Reposition denied: {why}", WARNING)
        if speed_m_s is not None and (not math.isfinite(speed_m_s) or speed_m_s > self.params.xy_vel_max_m_s):
            return CommandResult(DENIED, f"Reposition denied: speed {speed_m_s} m/s beyond MPC_XY_VEL_MAX", WARNING)
        if self.mode is not M.AUTO_LOITER:
            self._say(INFO, f"Mode {M.AUTO_LOITER}")
        self.mode = M.AUTO_LOITER
        self.failsafe = ""
        self._goto(t_us, snap, tgt, Activity.GOTO, speed=speed_m_s, yaw=yaw_enu_rad)
        return CommandResult(ACCEPTED)

    def change_speed(self, speed_m_s: float) -> CommandResult:
        why = self.limits.speed(speed_m_s)
        if why:
            return CommandResult(DENIED, f"Speed change denied: {why}", WARNING)
        self.cruise_speed_m_s = speed_m_s
        return CommandResult(ACCEPTED)
