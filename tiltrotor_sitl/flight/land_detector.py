"""The land detector and PX4's auto-disarm timers (COM_DISARM_LAND, COM_DISARM_PRFLT).

The ground plane reports contact (``Snapshot.on_ground``); :class:`LandDetector` turns it
into what the flight logic reacts to: a touchdown (``update`` returns True) and, while the
vehicle stays down armed, the disarm that is due (``disarm_due`` returns its reason).  After a
flight the delay is COM_DISARM_LAND; armed but never airborne it is COM_DISARM_PRFLT.
"""

from __future__ import annotations

from .params import FlightParams


class LandDetector:
    def __init__(self) -> None:
        self.on_ground = True
        #: the vehicle left the ground since it was armed
        self.airborne = False
        #: armed and on the ground since this time (None: in the air, or disarmed)
        self.landed_since_us: int | None = None

    def armed(self, t_us: int) -> None:
        self.airborne = False
        self.landed_since_us = t_us if self.on_ground else None

    def reset(self) -> None:
        """Respawned landed at home."""
        self.on_ground = True
        self.airborne = False

    def update(self, t_us: int, on_ground: bool, armed: bool) -> bool:
        """Take the contact at ``t_us``; True when an armed vehicle touched down just now."""
        was_on_ground = self.on_ground
        self.on_ground = on_ground
        if not armed:
            return False
        if not on_ground:
            if was_on_ground and not self.airborne:
                self.airborne = True
            self.landed_since_us = None
            return False
        if not was_on_ground:
            self.landed_since_us = t_us
            return True
        return False

    def _delay_s(self, prm: FlightParams) -> float:
        return prm.disarm_after_land_s if self.airborne else prm.disarm_preflight_s

    def disarm_deadline_us(self, prm: FlightParams) -> int | None:
        """When the auto-disarm is due (None: not counting, or disabled by a delay of 0)."""
        delay = self._delay_s(prm)
        if self.landed_since_us is None or delay <= 0:
            return None
        return self.landed_since_us + int(delay * 1e6)

    def disarm_due(self, t_us: int, prm: FlightParams) -> str:
        """The auto-disarm's reason when it is due at ``t_us``, else ""."""
        due = self.disarm_deadline_us(prm)
        if due is None or t_us < due:
            return ""
        return ("auto disarm: landed" if self.airborne
                else f"auto disarm: no takeoff within COM_DISARM_PRFLT = {self._delay_s(prm):g} s")
