"""OFFBOARD setpoints in the flight logic: any valid setpoint is proof of life in any mode and is
flown in OFFBOARD at the next control step (PX4).  The conversion itself is offboard.py and
profiles.py; this part decides which of them flies a setpoint."""

from __future__ import annotations

import math

from ..core.snapshot import Snapshot
from .offboard import reference_from_setpoint
from .profiles import OFFBOARD_GROUND_M, offboard_plan, velocity_ramp_plan
from .types import ACCEPTED, DENIED, INFO, WARNING, Activity, CommandResult, FlightMode, Setpoint

M = FlightMode


class OffboardMixin:
    """A part of :class:`~tiltrotor_sitl.flight.logic.FlightLogic` (a mixin: it uses the logic's state)."""


    # ---------------------------------------------------------------- offboard
    def validate_setpoint(self, sp: Setpoint) -> str:
        """'' when the setpoint is within the configured limits, else the reason (limits.py)."""
        return self.limits.setpoint(sp)

    def offboard_setpoint(self, t_us: int, snap: Snapshot, sp: Setpoint) -> CommandResult:
        """A setpoint message: proof of life in any mode, flown in OFFBOARD at the next control step."""
        why = self.limits.setpoint(sp)
        if why:
            return CommandResult(DENIED, f"Offboard setpoint rejected: {why}; keeping the last good target", WARNING)
        self._last_setpoint_us = t_us
        self._setpoint = sp
        if self.mode is M.AUTO_LOITER and self.failsafe.startswith("offboard") and self._failsafe_action_at_us:
            # the stream came back during the failsafe hold: return to OFFBOARD (PX4 does)
            self._say(INFO, "Offboard setpoints regained: back to OFFBOARD")
            self._enter_mode(t_us, snap, M.OFFBOARD, announce=False)
        if self.mode is M.OFFBOARD and self.armed:
            self._apply_setpoint(t_us, snap, sp)
        return CommandResult(ACCEPTED)

    def _apply_setpoint(self, t_us: int, snap: Snapshot, sp: Setpoint) -> None:
        """A position-only setpoint is flown as a limited plan (profiles.offboard_plan), re-planned
        only when its target changes; any setpoint with velocity or acceleration fields is its own
        feed-forward reference (offboard.py), within the limits limits.setpoint checked."""
        pos = sp.position_enu_m
        if all(not math.isnan(c) for c in pos) and all(math.isnan(c) for c in
                                                       (*sp.velocity_enu_m_s, *sp.acceleration_enu_m_s2)):
            yaw = self._ref.yaw_rad if math.isnan(sp.yaw_enu_rad) else sp.yaw_enu_rad
            key = (float(pos[0]), float(pos[1]), float(pos[2]), float(yaw))
            if key == self._offboard_target and self._activity in (Activity.OFFBOARD, Activity.GROUND):
                return  # the same target again (a 20 Hz stream): keep flying its plan
            self._offboard_target = key
            if self._on_ground and key[2] <= OFFBOARD_GROUND_M:
                self._ground_idle(snap)  # a target on the ground, from the ground: stay down
                return
            plan = offboard_plan(t_us, snap, self._rest_point(t_us, snap), key[:3], key[3], self.params)
            self._start_plan(t_us, plan, Activity.OFFBOARD)
            return
        self._offboard_target = None
        ref = reference_from_setpoint(t_us, sp, self._ref, snap.position_enu_m, self.params.offboard_loss_timeout_s)
        if all(math.isnan(c) for c in pos) and all(math.isnan(c) for c in sp.acceleration_enu_m_s2):
            # velocity only: reach it within the acceleration limits (a ramp from the velocity flown now)
            self._start_plan(t_us, velocity_ramp_plan(t_us, self._ref.at(t_us)[1], ref, self.params), Activity.OFFBOARD)
            return
        self._plan = None
        self._activity = Activity.OFFBOARD
        self._set_ref(ref)
