"""The land detector and PX4's auto-disarm timers (COM_DISARM_LAND, COM_DISARM_PRFLT).

The ground plane reports contact (``Snapshot.on_ground``); :class:`LandDetector` turns it
into what the flight logic reacts to: a touchdown (``update`` returns True) and, while the
vehicle stays down armed, the disarm that is due (``disarm_due`` returns its reason).  After a
flight the delay is COM_DISARM_LAND; armed but never airborne it is COM_DISARM_PRFLT.
"""

from __future__ import annotations

import math

from .params import FlightParams


def tilt_rad(euler_rad) -> float:
    """The angle between the body's up axis and the vertical: acos(cos(roll) cos(pitch))."""
    return math.acos(max(-1.0, min(1.0, math.cos(euler_rad[0]) * math.cos(euler_rad[1]))))


class LandDetector:
    def __init__(self) -> None:
        self.on_ground = True
        #: the vehicle left the ground since it was armed
        self.airborne = False
        #: armed and on the ground since this time (None: in the air, or disarmed)
        self.landed_since_us: int | None = None
        #: the descent rate and tilt of the last state seen in the air: the ground contact zeroes the
        #: velocity and levels the vehicle, so the impact is judged from the state just before it
        self.last_descent_m_s = 0.0
        self.last_tilt_rad = 0.0

    def armed(self, t_us: int) -> None:
        self.airborne = False
        self.landed_since_us = t_us if self.on_ground else None

    def reset(self) -> None:
        """Respawned landed at home."""
        self.on_ground = True
        self.airborne = False

    def observe_air(self, velocity_enu_m_s, euler_rad) -> None:
        """Remember the last in-air state (the one the impact is judged by)."""
        self.last_descent_m_s = -float(velocity_enu_m_s[2])
        self.last_tilt_rad = tilt_rad(euler_rad)

    def crash_reason(self, prm: FlightParams) -> str:
        """Why the touchdown just detected is a crash ("" for a landing): faster than
        TR_CRASH_SPEED, or tilted beyond MPC_TILTMAX_AIR, in the last state before contact."""
        if self.last_descent_m_s > prm.crash_speed_m_s:
            return (f"impact at {self.last_descent_m_s:.1f} m/s (> TR_CRASH_SPEED = {prm.crash_speed_m_s:g} m/s, "
                    f"tilt {math.degrees(self.last_tilt_rad):.0f} deg)")
        if self.last_tilt_rad > prm.tilt_max_air_rad:
            return (f"ground contact at {math.degrees(self.last_tilt_rad):.0f} deg tilt (> MPC_TILTMAX_AIR = "
                    f"{math.degrees(prm.tilt_max_air_rad):.0f} deg, {self.last_descent_m_s:.1f} m/s)")
        return ""

    def update(self, t_us: int, on_ground: bool, armed: bool) -> bool:
        """Take the contact at ``t_us``; True when a vehicle touched down just now (armed; a
        disarmed vehicle's touchdown is reported too, so a fall after a kill is judged)."""
        was_on_ground = self.on_ground
        self.on_ground = on_ground
        if not armed:
            return on_ground and not was_on_ground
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
