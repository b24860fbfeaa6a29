"""Arming and the pre-arm checks of the flight logic (PX4's rules: a gait the sign-fixed saturation
cannot hover is refused unless forced, OFFBOARD needs a live setpoint stream, MISSION needs a
mission, POSCTL/ALTCTL need live manual control, LAND/RTL/ORBIT are not armable, the vehicle must
be landed)."""

from __future__ import annotations

from ..core.events import Arm, Disarm
from ..core.snapshot import Snapshot
from .types import ACCEPTED, CRITICAL, DENIED, FAILED, INFO, Activity, CommandResult, FlightMode

M = FlightMode


def prearm_failures(mode: FlightMode, *, saturates: bool, gait_name: str, mission_loaded: bool,
                    offboard_signal: bool | None, manual_signal: bool | None = None) -> list[str]:
    """The pre-arm checks that fail for arming in ``mode`` (empty = armable), one reason each;
    ``offboard_signal`` / ``manual_signal`` None: the setpoint stream / MANUAL_CONTROL is not
    checked (no time given)."""
    out = []
    if saturates:
        out.append(f"gait {gait_name} cannot hover under the sign-fixed rotor saturation "
                   f"(force-arm to fly it anyway)")
    if not mode.armable:
        out.append(f"{mode} is not an armable mode")
    if mode is M.AUTO_MISSION and not mission_loaded:
        out.append("no mission loaded")
    if mode is M.OFFBOARD and offboard_signal is False:
        out.append("no offboard setpoint stream")
    if mode.needs_manual_control and manual_signal is False:
        out.append("no manual control input (MANUAL_CONTROL)")
    return out


class ArmingMixin:
    """A part of :class:`~tiltrotor_sitl.flight.logic.FlightLogic` (a mixin: it uses the logic's state)."""

    # ---------------------------------------------------------------- checks
    def preflight_failures(self, mode: str | None = None, t_us: int | None = None) -> list[str]:
        """The pre-arm checks that fail now (empty = armable); also SYS_STATUS' PREARM bit."""
        return prearm_failures(M(mode) if mode else self.mode, saturates=self.gait_predicts_saturation,
                               gait_name=self.gait_name, mission_loaded=bool(self.mission.items),
                               offboard_signal=None if t_us is None else self._offboard_signal(t_us),
                               manual_signal=None if t_us is None else self.manual_signal(t_us))

    # ---------------------------------------------------------------- arming
    def arm(self, t_us: int, snap: Snapshot, force: bool = False) -> CommandResult:
        if self.armed:
            return CommandResult(ACCEPTED)
        if not force:
            fails = self.preflight_failures(self.mode, t_us)
            if not self._on_ground:
                fails.append("vehicle is not landed")
            if fails:
                text = "Arming denied: " + "; ".join(fails)
                return CommandResult(DENIED, text[:200], CRITICAL)
        self.armed = True
        self.land_detector.armed(t_us)
        self._events.append(Arm())
        self._say(INFO, "Armed" + (" (forced)" if force else "") + f" in {self.mode}")
        # the mode decides what arming means
        if self.mode is M.AUTO_TAKEOFF:
            self._start_takeoff(t_us, snap)
        elif self.mode is M.AUTO_MISSION:
            why = self._mission_begin(t_us, snap)
            if why:  # armed for this mission only: disarm again, and stay in AUTO.MISSION (PX4 refuses the arm)
                self.disarm(t_us, snap, force=True, reason="the mission could not start")
                return CommandResult(FAILED, f"Arming failed: {why}; disarmed", CRITICAL)
        elif self.mode is M.OFFBOARD and self._setpoint is not None:
            self._apply_setpoint(t_us, snap, self._setpoint)
        else:
            self._hold(t_us, snap)
        return CommandResult(ACCEPTED)

    def disarm(self, t_us: int, snap: Snapshot, force: bool = False, reason: str = "") -> CommandResult:
        if not self.armed:
            return CommandResult(ACCEPTED)
        if not force and not self._on_ground:
            return CommandResult(DENIED, "Disarming denied: not landed (force to disarm in the air)", CRITICAL)
        self.armed = False
        self._events.append(Disarm())
        self._plan = None
        self._activity = Activity.IDLE
        self._say(INFO, "Disarmed" + (f" ({reason})" if reason else ""))
        if self._on_ground:
            self._ground_idle(snap)
        if self.mode in (M.AUTO_LAND, M.AUTO_RTL):
            # the landing is over: back to Hold, so the vehicle can be armed again
            self.mode = M.AUTO_LOITER
            self.failsafe = ""
            self._say(INFO, f"Mode {M.AUTO_LOITER}")
        return CommandResult(ACCEPTED)
