"""The mission sequencer: which item is current, and what to fly next.

Pure decisions: :class:`Mission` never moves the vehicle; its methods return a list of
:data:`Step` (fly to this target, take off, land, return, hold, change speed, report an item
reached, say something) that :class:`~tiltrotor_sitl.flight.logic.FlightLogic` carries out in
order.  Stop-and-go, as PX4 flies a plain mission: an item is reached when the profile has
arrived and the vehicle is within the acceptance radius (NAV_ACC_RAD, or a waypoint's
param2), then it waits param1 seconds (WAYPOINT, LOITER_TIME) or for ever (LOITER_UNLIM).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Union

from ..core import frames
from .types import (DO_CHANGE_SPEED, DO_JUMP, DO_LAND_START, INFO, INSTANT_COMMANDS, NAV_LAND, NAV_LOITER_TIME, NAV_LOITER_UNLIM,
                    NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF, NAV_WAYPOINT, CommandResult, DENIED, WARNING, MissionItem,
                    MissionState, ACCEPTED)

#: LOITER_UNLIM waits until this simulation time (never)
FOREVER_US = 2 ** 62
#: the passes over items done at once (DO_* items, LAND/RTL on the ground) one start may make
#: beyond len(items): a bound, since a DO_JUMP can loop over instant items only.  Without jumps a
#: start passes at most len(items); beyond len(items) + this the mission ends and the vehicle
#: holds, with a STATUSTEXT (README "Mission items").
MAX_INSTANT_PASSES = 10_000


@dataclass(frozen=True)
class TakeOff:
    """Climb to ``alt_m`` above home.  ``implicit``: PX4's takeoff before a mission that
    starts on the ground without a takeoff item (the logic's own takeoff, announced)."""

    alt_m: float
    implicit: bool = False


@dataclass(frozen=True)
class FlyTo:
    target_enu_m: tuple[float, float, float]
    yaw_enu_rad: float | None = None


@dataclass(frozen=True)
class Land:
    pass


@dataclass(frozen=True)
class ReturnHome:
    """The mission hands over to AUTO.RTL (the mission is complete)."""


@dataclass(frozen=True)
class Hold:
    pass


@dataclass(frozen=True)
class ChangeSpeed:
    speed_m_s: float


@dataclass(frozen=True)
class Reached:
    seq: int


@dataclass(frozen=True)
class Say:
    severity: int
    text: str


Step = Union[TakeOff, FlyTo, Land, ReturnHome, Hold, ChangeSpeed, Reached, Say]


@dataclass
class Mission:
    """The uploaded items and where the vehicle is in them."""

    items: list[MissionItem] = field(default_factory=list)
    current: int = 0
    state: MissionState = MissionState.IDLE
    reached_sent: bool = False
    wait_until_us: int = 0
    #: seq/total/state changed since the service last announced MISSION_CURRENT
    changed: bool = True
    #: DO_JUMP: jumps taken per DO_JUMP item (seq -> count), as PX4's do_jump_current_count
    jumps_done: dict[int, int] = field(default_factory=dict)
    #: the item a DO_JUMP being passed sends the mission to (None: the next one)
    jump_to: int | None = None

    # ---------------------------------------------------------------- views
    @property
    def active(self) -> bool:
        return bool(self.items) and self.state is not MissionState.DONE and self.current < len(self.items)

    def mavlink_state(self, flying_it: bool) -> int:
        """MISSION_STATE: 1 no mission, 2 not started, 3 active, 4 paused, 5 complete."""
        if not self.items:
            return 1
        if self.state is MissionState.DONE:
            return 5
        if flying_it:
            return 3
        return 2 if self.current == 0 and self.state is MissionState.IDLE else 4

    def land_start_index(self) -> int | None:
        """The first DO_LAND_START item (the mission's landing sequence, PX4), None without one."""
        return next((it.seq for it in self.items if it.command == DO_LAND_START), None)

    def acceptance_radius_m(self, default_m: float) -> float:
        item = self.items[self.current]
        return item.param2 if item.command == NAV_WAYPOINT and item.param2 > 0 else default_m

    def set_current(self, seq: int) -> CommandResult:
        if not 0 <= seq < len(self.items):
            return CommandResult(DENIED, f"Mission item {seq} does not exist ({len(self.items)} items)", WARNING)
        self.current = seq
        self.state = MissionState.IDLE
        self.changed = True
        return CommandResult(ACCEPTED)

    # ---------------------------------------------------------------- decisions
    def begin(self, on_ground: bool, here_enu_m, takeoff_alt_m: float) -> list[Step]:
        """Start (or resume) the mission at the current item (from 0 after it finished)."""
        if self.state is MissionState.DONE or self.current >= len(self.items):
            self.current = 0
            self.jumps_done.clear()  # a mission flown again repeats its jumps (PX4 resets the counters)
        self.state = MissionState.IDLE
        self.changed = True
        return self._start_items(on_ground, here_enu_m, takeoff_alt_m)

    def tick(self, t_us: int, arrived: bool, on_ground: bool, here_enu_m, takeoff_alt_m: float) -> list[Step]:
        """Called every logic tick while the mission is flown; ``arrived``: the current
        profile has ended within the acceptance radius."""
        if not self.active:
            return []
        st = self.state
        if st is MissionState.TAKEOFF_IMPLICIT and arrived:
            self.state = MissionState.IDLE
            return self._start_items(on_ground, here_enu_m, takeoff_alt_m)
        if st in (MissionState.TAKEOFF, MissionState.GOTO) and arrived:
            return self.reached(t_us, on_ground, here_enu_m, takeoff_alt_m)
        if st is MissionState.WAIT and t_us >= self.wait_until_us:
            return self._next(on_ground, here_enu_m, takeoff_alt_m)
        if st is MissionState.LAND_APPROACH and arrived:
            self.state = MissionState.LAND
            return [Land()]
        return []

    def reached(self, t_us: int, on_ground: bool, here_enu_m, takeoff_alt_m: float) -> list[Step]:
        """The current item is reached (or its landing touched down): wait, or go on."""
        item = self.items[self.current]
        out = self._mark_reached(item)
        if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME) and item.param1 > 0:
            self.state = MissionState.WAIT
            self.wait_until_us = t_us + int(item.param1 * 1e6)
            return out
        if item.command == NAV_LOITER_UNLIM:
            self.state = MissionState.WAIT
            self.wait_until_us = FOREVER_US
            return out
        return out + self._next(on_ground, here_enu_m, takeoff_alt_m)

    # ---------------------------------------------------------------- internals
    def _next(self, on_ground: bool, here_enu_m, takeoff_alt_m: float) -> list[Step]:
        out: list[Step] = []
        if self._advance(on_ground, out):
            out += self._start_items(on_ground, here_enu_m, takeoff_alt_m)
        return out

    def _mark_reached(self, item: MissionItem) -> list[Step]:
        if self.reached_sent:
            return []
        self.reached_sent = True
        return [Reached(item.seq)]

    def _start_items(self, on_ground: bool, here_enu_m, takeoff_alt_m: float) -> list[Step]:
        """Start the current item.  Items that are done at once (DO_* items; LAND or RTL on the
        ground) are passed in a loop, never by recursion: 600 DO_CHANGE_SPEED items in a row
        used to overflow Python's stack (README "Hardening report" class 9).  Without DO_JUMP each
        pass moves to a later item; a DO_JUMP may loop over instant items only, so the loop is
        bounded by MAX_INSTANT_PASSES, after which the mission ends and the vehicle holds."""
        out: list[Step] = []
        for _ in range(len(self.items) + MAX_INSTANT_PASSES):
            if not self._start_one(on_ground, here_enu_m, takeoff_alt_m, out) or not self._advance(on_ground, out):
                return out
        self.state = MissionState.DONE
        self.changed = True
        out.append(Say(WARNING, f"Mission: {len(self.items) + MAX_INSTANT_PASSES} items passed without a "
                                "position to fly (a DO_JUMP loop without a waypoint); holding"))
        if not on_ground:
            out.append(Hold())
        return out

    def _start_one(self, on_ground: bool, here, takeoff_alt_m: float, out: list[Step]) -> bool:
        """Start the current item; True when it was done at once (and reported reached)."""
        item = self.items[self.current]
        self.reached_sent = False
        target = tuple(here[k] if math.isnan(item.position_enu_m[k]) else item.position_enu_m[k] for k in range(3))
        if item.command in INSTANT_COMMANDS:
            if item.command == DO_CHANGE_SPEED and item.param2 > 0:  # -1 or NaN: no change (MAVLink)
                out.append(ChangeSpeed(item.param2))
            elif item.command == DO_JUMP:
                # param1 the target item, param2 the repeat count (validated: an item, 0..MAX_JUMP_REPEAT)
                done = self.jumps_done.get(item.seq, 0)
                if done < int(item.param2):
                    self.jumps_done[item.seq] = done + 1
                    self.jump_to = int(item.param1)
            out += self._mark_reached(item)  # DO_LAND_START and payload items: nothing to do
            return True
        if on_ground and item.command != NAV_TAKEOFF:
            if item.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
                out += self._mark_reached(item)
                return True
            # PX4 takes off first when a mission starts on the ground without a takeoff item
            alt = max(target[2], takeoff_alt_m)
            out.append(Say(INFO, f"Mission: taking off to {alt:.1f} m first"))
            self.state = MissionState.TAKEOFF_IMPLICIT
            out.append(TakeOff(alt, implicit=True))
            return False
        if item.command == NAV_TAKEOFF:
            self.state = MissionState.TAKEOFF
            out.append(TakeOff(target[2] if not math.isnan(item.position_enu_m[2]) else takeoff_alt_m))
        elif item.command in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM):
            self.state = MissionState.GOTO
            # param4: the MAVLink item's yaw, degrees in NED (NaN: keep the heading)
            yaw = frames.yaw_ned_to_enu(math.radians(item.param4)) if math.isfinite(item.param4) else None
            out.append(FlyTo(target, yaw))
        elif item.command == NAV_LAND:
            self.state = MissionState.LAND_APPROACH
            out.append(FlyTo((target[0], target[1], here[2])))
        elif item.command == NAV_RETURN_TO_LAUNCH:
            # PX4 flies a mission's RTL outside the mission: the item is reached at once, the
            # mission is complete, and the mode becomes AUTO.RTL (PX4's commander switches on the
            # navigator's NAV_RETURN_TO_LAUNCH command). So after the landing the vehicle is not
            # left in AUTO.MISSION, where the next arm would fly the mission again.
            out += self._mark_reached(item)
            self.state = MissionState.DONE
            self.changed = True
            out.append(Say(INFO, "Mission finished: returning"))
            out.append(ReturnHome())
        return False

    def _advance(self, on_ground: bool, out: list[Step]) -> bool:
        """Move past the current item: True when there is a next one to start; False when
        the mission is finished (after LAND/RTL, or the last item), holding if airborne."""
        item = self.items[self.current]
        nxt, self.jump_to = (self.current + 1 if self.jump_to is None else self.jump_to), None
        if item.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH) or nxt >= len(self.items):
            self.state = MissionState.DONE
            self.changed = True
            out.append(Say(INFO, "Mission finished" + ("" if on_ground else ", holding")))
            if not on_ground:
                out.append(Hold())
            return False
        self.current = nxt
        self.changed = True
        return True
