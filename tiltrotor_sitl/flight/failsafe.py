"""The failsafes of the flight logic: offboard setpoint loss (COM_OF_LOSS_T: hold, then after
COM_FAIL_ACT_T land, as PX4) and the decoupling-margin watch (TR_DET_WARN, with hysteresis)."""

from __future__ import annotations

from ..core.snapshot import Snapshot
from .types import WARNING, FlightMode

M = FlightMode


class FailsafeMixin:
    """A part of :class:`~tiltrotor_sitl.flight.logic.FlightLogic` (a mixin: it uses the logic's state)."""

    def _offboard_loss_check(self, t_us: int, snap: Snapshot) -> None:
        """OFFBOARD without a setpoint for COM_OF_LOSS_T: hold now, land COM_FAIL_ACT_T later (PX4)."""
        prm = self.params
        last = self._last_setpoint_us
        if last is None or t_us - last >= int(prm.offboard_loss_timeout_s * 1e6):
            self.mode = M.AUTO_LOITER
            self.failsafe = "offboard setpoint loss: hold"
            self._failsafe_action_at_us = t_us + int(prm.failsafe_action_delay_s * 1e6)
            self._say(WARNING, f"Failsafe: offboard setpoints lost for COM_OF_LOSS_T = "
                               f"{prm.offboard_loss_timeout_s:g} s: hold, land in "
                               f"{prm.failsafe_action_delay_s:g} s")
            self._hold(t_us, snap)

    def _failsafe_action_tick(self, t_us: int, snap: Snapshot) -> None:
        """The failsafe hold has lasted COM_FAIL_ACT_T: land."""
        if self._failsafe_action_at_us is not None and t_us >= self._failsafe_action_at_us:
            self._failsafe_action_at_us = None
            self.failsafe = "offboard setpoint loss: land"
            self._say(WARNING, "Failsafe: landing")
            self.mode = M.AUTO_LAND
            self._land(t_us, snap)

    def _det_watch(self, snap: Snapshot) -> None:
        """Decoupling margin watch (with hysteresis: re-arms above twice the threshold)."""
        prm = self.params
        if self.armed and not snap.on_ground:
            if snap.det_ratio < prm.det_warn_ratio and not self._det_warned:
                self._det_warned = True
                self._say(WARNING, f"Decoupling margin low: |det D|/|det D_hover| = {snap.det_ratio:.3g} "
                                   f"(< TR_DET_WARN = {prm.det_warn_ratio:g})")
            elif snap.det_ratio > 2.0 * prm.det_warn_ratio:
                self._det_warned = False
