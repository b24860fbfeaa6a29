"""The failsafes of the flight logic: offboard setpoint loss (COM_OF_LOSS_T: hold, then after
COM_FAIL_ACT_T land, as PX4), manual-control loss in the stick modes (COM_RC_LOSS_T: hold, then
after COM_FAIL_ACT_T NAV_RCL_ACT: 1 hold, 2 return, 3 land; flight/manual.py) and the
decoupling-margin watch (TR_DET_WARN, with hysteresis).

The decisions are pure functions of the state they read (:func:`decide_failsafe`,
:func:`det_warned`); the mixin only applies what they return (docs/architecture.md,
"The flight logic's decisions")."""

from __future__ import annotations

import enum

from ..core.snapshot import Snapshot
from .params import FlightParams
from .types import WARNING, FlightMode

M = FlightMode


class FailsafeAction(enum.Enum):
    """What a failsafe asks for at one tick."""

    NONE = "none"
    #: OFFBOARD lost its setpoints for COM_OF_LOSS_T: hold (AUTO.LOITER), land COM_FAIL_ACT_T later
    HOLD = "hold"
    #: the failsafe hold has lasted COM_FAIL_ACT_T: land (AUTO.LAND)
    LAND = "land"
    #: a stick mode lost MANUAL_CONTROL for COM_RC_LOSS_T: hold, NAV_RCL_ACT COM_FAIL_ACT_T later
    RC_HOLD = "rc_hold"
    #: the manual-control hold has lasted COM_FAIL_ACT_T: NAV_RCL_ACT 2, return (AUTO.RTL)
    RETURN = "return"
    #: ... NAV_RCL_ACT 1: the hold is the action (it stays)
    STAY = "stay"


#: NAV_RCL_ACT's values -> the action after the hold
RCL_ACTIONS = {1: FailsafeAction.STAY, 2: FailsafeAction.RETURN, 3: FailsafeAction.LAND}
#: the failsafe text's prefix of a manual-control loss
MANUAL_LOSS = "manual control loss"


def offboard_lost(t_us: int, last_setpoint_us: int | None, prm: FlightParams) -> bool:
    """No setpoint for COM_OF_LOSS_T (or none ever)."""
    return last_setpoint_us is None or t_us - last_setpoint_us >= int(prm.offboard_loss_timeout_s * 1e6)


def offboard_signal(t_us: int, last_setpoint_us: int | None, prm: FlightParams) -> bool:
    """A live setpoint stream: the last setpoint is at most COM_OF_LOSS_T old (what arming and
    the switch to OFFBOARD require)."""
    return last_setpoint_us is not None and t_us - last_setpoint_us <= int(prm.offboard_loss_timeout_s * 1e6)


def manual_signal(t_us: int, last_manual_us: int | None, prm: FlightParams) -> bool:
    """Live manual control: the last MANUAL_CONTROL is at most COM_RC_LOSS_T old."""
    return last_manual_us is not None and t_us - last_manual_us <= int(prm.rc_loss_timeout_s * 1e6)


def decide_failsafe(t_us: int, mode: FlightMode, last_setpoint_us: int | None, action_at_us: int | None,
                    prm: FlightParams, last_manual_us: int | None = None, cause: str = "") -> FailsafeAction:
    """The failsafe decision of an armed vehicle at ``t_us`` (``cause``: the failsafe now on, "" none)."""
    if mode is M.OFFBOARD and offboard_lost(t_us, last_setpoint_us, prm):
        return FailsafeAction.HOLD
    if mode.needs_manual_control and not manual_signal(t_us, last_manual_us, prm):
        return FailsafeAction.RC_HOLD
    if action_at_us is not None and t_us >= action_at_us:
        return RCL_ACTIONS[prm.rc_loss_action] if cause.startswith(MANUAL_LOSS) else FailsafeAction.LAND
    return FailsafeAction.NONE


def det_warned(in_air: bool, det_ratio: float, warned: bool, prm: FlightParams) -> bool:
    """The decoupling-margin warning's state after this tick: set below TR_DET_WARN in the air,
    re-armed above twice the threshold (hysteresis), else kept."""
    if not in_air:
        return warned
    if det_ratio < prm.det_warn_ratio:
        return True
    if det_ratio > 2.0 * prm.det_warn_ratio:
        return False
    return warned


class FailsafeMixin:
    """A part of :class:`~tiltrotor_sitl.flight.logic.FlightLogic` (a mixin: it uses the logic's state)."""

    def _offboard_signal(self, t_us: int) -> bool:
        return offboard_signal(t_us, self._last_setpoint_us, self.params)

    def _decide_failsafe(self, t_us: int) -> FailsafeAction:
        return decide_failsafe(t_us, self.mode, self._last_setpoint_us, self._failsafe_action_at_us, self.params,
                               self._last_manual_us, self.failsafe)

    def _failsafe_hold(self, t_us: int, snap: Snapshot, failsafe: str, text: str) -> FailsafeAction:
        """A failsafe's hold: AUTO.LOITER now, its action COM_FAIL_ACT_T later; the decision that
        follows (a COM_FAIL_ACT_T of 0 acts in the same tick)."""
        self.mode = M.AUTO_LOITER
        self.failsafe = failsafe
        self._failsafe_action_at_us = t_us + int(self.params.failsafe_action_delay_s * 1e6)
        self._say(WARNING, text)
        self._hold(t_us, snap)
        return self._decide_failsafe(t_us)

    def _failsafe_tick(self, t_us: int, snap: Snapshot) -> None:
        """Apply what :func:`decide_failsafe` decides (a COM_FAIL_ACT_T of 0 acts in the same tick)."""
        prm = self.params
        action = self._decide_failsafe(t_us)
        if action is FailsafeAction.RC_HOLD:
            self._stick_mode = self.mode
            act = {1: "hold", 2: "return", 3: "land"}[prm.rc_loss_action]
            action = self._failsafe_hold(t_us, snap, f"{MANUAL_LOSS}: hold",
                                         f"Failsafe: manual control lost for COM_RC_LOSS_T = {prm.rc_loss_timeout_s:g} "
                                         f"s: hold, NAV_RCL_ACT = {prm.rc_loss_action} ({act}) in "
                                         f"{prm.failsafe_action_delay_s:g} s")
        if action is FailsafeAction.STAY:
            self._failsafe_action_at_us = None
        if action is FailsafeAction.RETURN:
            self._failsafe_act(t_us, snap, f"{MANUAL_LOSS}: return", "Failsafe: returning (NAV_RCL_ACT 2)",
                               M.AUTO_RTL, self._rtl)
        if action is FailsafeAction.HOLD:
            action = self._failsafe_hold(t_us, snap, "offboard setpoint loss: hold",
                                         f"Failsafe: offboard setpoints lost for COM_OF_LOSS_T = "
                                         f"{prm.offboard_loss_timeout_s:g} s: hold, land in "
                                         f"{prm.failsafe_action_delay_s:g} s")
        if action is FailsafeAction.LAND:
            self._failsafe_act(t_us, snap, f"{self.failsafe.split(':')[0]}: land", "Failsafe: landing",
                               M.AUTO_LAND, self._land)

    def _failsafe_act(self, t_us: int, snap: Snapshot, failsafe: str, text: str, mode: FlightMode, fly) -> None:
        """A failsafe's action after its hold: switch to ``mode`` and fly it (``fly(t_us, snap)``)."""
        self._failsafe_action_at_us = None
        self.failsafe = failsafe
        self._say(WARNING, text)
        self.mode = mode
        fly(t_us, snap)

    def _det_watch(self, snap: Snapshot) -> None:
        """Decoupling margin watch: say so when :func:`det_warned` sets the warning."""
        prm = self.params
        was = self._det_warned
        self._det_warned = det_warned(self.armed and not snap.on_ground, snap.det_ratio, was, prm)
        if self._det_warned and not was:
            self._say(WARNING, f"Decoupling margin low: |det D|/|det D_hover| = {snap.det_ratio:.3g} "
                               f"(< TR_DET_WARN = {prm.det_warn_ratio:g})")
