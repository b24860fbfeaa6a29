"""The command protocol: COMMAND_LONG / COMMAND_INT -> the vehicle, answered with COMMAND_ACK.

A table (``MAV_CMD_* -> handler``), as message handling is in endpoint.py.  Each handler
gets the command's params resolved once (:class:`Command`: COMMAND_INT's lat/lon in degrees
with 0 meaning "not given", COMMAND_LONG's param5..7 as lat, lon, alt in MAV_FRAME_GLOBAL)
and returns the :class:`~tiltrotor_sitl.flight.types.CommandResult` to acknowledge, plus
optionally what to send after the ACK (GET_MESSAGE_INTERVAL's MESSAGE_INTERVAL, the message
REQUEST_MESSAGE asked for).  A command not in the table is ACKed UNSUPPORTED.  The reason of a
refusal goes out as STATUSTEXT first, then the ACK (QGC shows the text with the failure).
A handler that raises is answered FAILED with the exception's one-line text: the loop goes on.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as mav

from ..core import frames
from ..flight.types import ACCEPTED, DENIED, FAILED, FORCE_MAGIC, UNSUPPORTED, CommandResult, FlightMode, Severity
from . import px4

GLOBAL_REL = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_WARN = Severity.WARNING

#: what a handler returns: the result to ACK, or the result and what to send after the ACK
Answer = CommandResult | tuple[CommandResult, Callable[[], None]]


@dataclass(frozen=True)
class Command:
    """One COMMAND_LONG or COMMAND_INT, its position resolved (degrees, metres; NaN = not given)."""

    command: int
    params: tuple[float, float, float, float]
    frame: int
    lat_deg: float
    lon_deg: float
    alt_m: float

    @staticmethod
    def from_msg(msg, is_int: bool) -> "Command":
        p = (msg.param1, msg.param2, msg.param3, msg.param4)
        if is_int:
            lat = msg.x * 1e-7 if msg.x != 0 else math.nan
            lon = msg.y * 1e-7 if msg.y != 0 else math.nan
            return Command(msg.command, p, msg.frame, lat, lon, msg.z)
        return Command(msg.command, p, mav.MAV_FRAME_GLOBAL, msg.param5, msg.param6, msg.param7)


def small_int(x: float, hi: int = 255) -> int | None:
    """A command parameter that must be an integer in [0, hi]; None when it is not."""
    if not math.isfinite(x) or x != int(x) or not 0 <= x <= hi:
        return None
    return int(x)


class CommandProtocol:
    """One vehicle's command handling (the endpoint owns it; ``ep`` sends the replies)."""

    def __init__(self, endpoint):
        self.ep = endpoint
        self.table: dict[int, Callable[[object, Command], Answer]] = {
            mav.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mav.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            mav.MAV_CMD_NAV_LAND: lambda ls, c: self._fl.land(*self._now),
            mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda ls, c: self._fl.rtl(*self._now),
            mav.MAV_CMD_DO_SET_MODE: self._do_set_mode,
            mav.MAV_CMD_DO_REPOSITION: self._reposition,
            mav.MAV_CMD_DO_ORBIT: self._orbit,
            mav.MAV_CMD_DO_CHANGE_SPEED: lambda ls, c: self._fl.change_speed(c.params[1]),
            mav.MAV_CMD_MISSION_START: self._mission_start,
            mav.MAV_CMD_DO_LAND_START: self._land_start,
            mav.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
            mav.MAV_CMD_SET_MESSAGE_INTERVAL: lambda ls, c: self.ep._set_interval(ls, c.params[0], c.params[1]),
            mav.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval,
            mav.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_message,
            mav.MAV_CMD_GET_HOME_POSITION: self._request_message,
            mav.MAV_CMD_DO_SET_HOME: lambda ls, c: CommandResult(DENIED, "Home is fixed for the run (set it with "
                                                                         "--home)", _WARN),
        }

    @property
    def _fl(self):
        return self.ep.vehicle.flight

    @property
    def _now(self):
        v = self.ep.vehicle
        return v.t_us, v.snapshot

    # ---------------------------------------------------------------- the protocol
    def handle(self, ls, msg, is_int: bool) -> None:
        cmd = msg.command
        then = None
        try:
            h = self.table.get(cmd)
            ans = h(ls, Command.from_msg(msg, is_int)) if h is not None else CommandResult(UNSUPPORTED, "")
            res, then = ans if isinstance(ans, tuple) else (ans, None)
            if then is not None:
                self.ack(ls, msg, cmd, res)
                then()
                return
        except Exception as exc:  # never let a handler take the loop down; the client gets FAILED
            res = CommandResult(FAILED, f"Command {cmd} failed: {type(exc).__name__}: {exc}", Severity.ERROR)
        self.ack(ls, msg, cmd, res)

    def ack(self, ls, msg, command: int, res: CommandResult) -> None:
        if res.text:  # the reason first, then the result
            self.ep.vehicle.say(res.severity, res.text)
        self.ep.reply(ls, mav.MAVLINK_MSG_ID_COMMAND_ACK, command, res.result, 0, 0, msg.get_srcSystem(),
                      msg.get_srcComponent())

    # ---------------------------------------------------------------- handlers
    def _arm_disarm(self, ls, c: Command) -> Answer:
        p = c.params
        force = abs(p[1] - FORCE_MAGIC) < 0.5
        if p[0] == 1.0:
            return self._fl.arm(*self._now, force)
        if p[0] == 0.0:
            return self._fl.disarm(*self._now, force)
        return CommandResult(DENIED, f"ARM_DISARM: param1 must be 0 or 1, got {p[0]}", _WARN)

    def _takeoff(self, ls, c: Command) -> Answer:
        v = self.ep.vehicle
        alt, frame = c.alt_m, c.frame
        if math.isinf(alt):  # NaN means "the default altitude" (MAVLink); infinity means nothing
            return CommandResult(DENIED, f"Takeoff denied: altitude {alt} is not a number of metres", _WARN)
        if math.isnan(alt):
            rel = None
        else:
            rel = alt if frame in GLOBAL_REL else alt - v.home.alt_m
            if rel < 0.5:
                return CommandResult(DENIED, f"Takeoff denied: altitude {alt:g} m "
                                             f"{'above home' if frame in GLOBAL_REL else 'AMSL'} "
                                             f"is {rel:.1f} m relative to home (param7 is AMSL as in PX4; "
                                             f"home is at {v.home.alt_m:g} m)", _WARN)
        return v.flight.takeoff(v.t_us, v.snapshot, rel)

    def _do_set_mode(self, ls, c: Command) -> Answer:
        nums = [small_int(x) for x in c.params[:3]]
        if None in nums:
            return CommandResult(DENIED, f"DO_SET_MODE: invalid mode numbers {c.params[:3]}", _WARN)
        return self.set_mode(*nums)

    def set_mode(self, base: int, main: int, sub: int) -> CommandResult:
        """DO_SET_MODE and SET_MODE: PX4 custom modes only."""
        v = self.ep.vehicle
        if not base & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return CommandResult(DENIED, "Mode change denied: only PX4 custom modes are supported "
                                         "(base_mode needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)", _WARN)
        name = px4.decode(main, sub)
        if name is None:
            return CommandResult(DENIED, f"Mode {px4.describe(main, sub)} is not supported by this vehicle "
                                         f"(it flies {', '.join(px4.MODES)})", _WARN)
        return v.flight.set_mode(v.t_us, v.snapshot, name)

    def _position(self, c: Command, what: str) -> tuple[float, float, float] | CommandResult:
        """The command's lat/lon/alt as ENU (NaN axes: not given), or the refusal."""
        v = self.ep.vehicle
        lat, lon, alt, frame = c.lat_deg, c.lon_deg, c.alt_m, c.frame
        if frame not in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT, *GLOBAL_REL):
            return CommandResult(DENIED, f"{what} denied: frame {frame} is not supported", _WARN)
        if any(math.isinf(x) for x in (lat, lon, alt)):  # NaN: "keep the current value"; inf: nonsense
            return CommandResult(DENIED, f"{what} denied: latitude/longitude/altitude {lat}, {lon}, {alt} "
                                         f"(NaN keeps the current value; infinity is not a position)", _WARN)
        if not (math.isnan(lat) or -90.0 <= lat <= 90.0) or not (math.isnan(lon) or -180.0 <= lon <= 180.0):
            return CommandResult(DENIED, f"{what} denied: latitude/longitude ({lat}, {lon}) out of range", _WARN)
        if math.isfinite(alt):
            alt_amsl = alt + v.home.alt_m if frame in GLOBAL_REL else alt
        else:
            alt_amsl = v.home.alt_m + v.snapshot.position_enu_m[2]
        if math.isfinite(lat) and math.isfinite(lon):
            e, n, u = v.geo.geodetic_to_enu(lat, lon, alt_amsl)
        else:
            e, n, u = math.nan, math.nan, alt_amsl - v.home.alt_m
        return e, n, u if math.isfinite(alt) else math.nan

    def _orbit(self, ls, c: Command) -> Answer:
        """MAV_CMD_DO_ORBIT: radius, velocity, yaw behaviour, centre (flight/orbit.py).  The
        altitude is AMSL whatever the frame: PX4's FlightTaskOrbit reads param7 as AMSL (MAVSDK's
        do_orbit sends absolute_altitude_m in a COMMAND_INT whose frame says relative)."""
        pos = self._position(dataclasses.replace(c, frame=mav.MAV_FRAME_GLOBAL), "Orbit")
        if isinstance(pos, CommandResult):
            return pos
        p = c.params
        if any(math.isinf(x) for x in p[:3]):
            return CommandResult(DENIED, f"Orbit denied: radius/velocity/yaw behaviour {p[:3]} is infinite", _WARN)
        return self._fl.orbit(*self._now, p[0], p[1], p[2], pos[:2], pos[2])

    def _reposition(self, ls, c: Command) -> Answer:
        v = self.ep.vehicle
        p = c.params
        pos = self._position(c, "Reposition")
        if isinstance(pos, CommandResult):
            return pos
        if any(math.isinf(x) for x in (p[0], p[3])):
            return CommandResult(DENIED, f"Reposition denied: speed {p[0]} / yaw {p[3]} is infinite", _WARN)
        target = pos  # NaN axes keep the vehicle's (FlightLogic.reposition)
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else None
        yaw = frames.yaw_ned_to_enu(math.radians(p[3])) if math.isfinite(p[3]) else None
        return v.flight.reposition(v.t_us, v.snapshot, target, speed, yaw)

    def _mission_start(self, ls, c: Command) -> Answer:
        first = small_int(c.params[0], 65535)
        if first is None and self._fl.mission.items:
            return CommandResult(DENIED, f"Mission start denied: first item {c.params[0]} is not valid", _WARN)
        return self._start_mission_at(first, "Mission start denied: no mission loaded")

    def _land_start(self, ls, c: Command) -> Answer:
        """DO_LAND_START (MAVProxy's ``land``): fly the mission from its landing sequence, as PX4
        (the first DO_LAND_START item, in AUTO.MISSION); denied without one."""
        return self._start_mission_at(self._fl.mission.land_start_index(),
                                      "Land start denied: the mission has no landing sequence (DO_LAND_START item)")

    def _start_mission_at(self, first: int | None, why_not: str) -> Answer:
        fl = self._fl
        if not fl.mission.items or first is None:
            return CommandResult(DENIED, why_not, _WARN)
        res = fl.set_mission_current(*self._now, first)
        if res.ok:
            res = fl.set_mode(*self._now, FlightMode.AUTO_MISSION)
        return res

    def _set_mission_current(self, ls, c: Command) -> Answer:
        seq = small_int(c.params[0], 65535)
        if seq is None:
            return CommandResult(DENIED, f"Mission item {c.params[0]} is not valid", _WARN)
        return self._fl.set_mission_current(*self._now, seq)

    def _get_interval(self, ls, c: Command) -> Answer:
        ep = self.ep
        mid = small_int(c.params[0], 1 << 24)
        if mid is None:
            return CommandResult(DENIED, f"GET_MESSAGE_INTERVAL: bad message id {c.params[0]}", _WARN)
        interval = ls.schedule.interval(mid) if mid in ep.telemetry.streamable else 0
        return CommandResult(ACCEPTED), lambda: ep.reply(ls, mav.MAVLINK_MSG_ID_MESSAGE_INTERVAL, mid, interval)

    def _request_message(self, ls, c: Command) -> Answer:
        ep = self.ep
        cmd, p0 = c.command, c.params[0]
        mid = {mav.MAV_CMD_REQUEST_MESSAGE: int(p0) if math.isfinite(p0) else -1,
               mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
               mav.MAV_CMD_GET_HOME_POSITION: mav.MAVLINK_MSG_ID_HOME_POSITION}[cmd]
        if mid not in ep.telemetry.builders or ep.telemetry.snap is None:
            return CommandResult(UNSUPPORTED)

        def send() -> None:
            for payload in ep.telemetry.payloads(mid):
                ep._queue(ls, mid, payload)
        return CommandResult(ACCEPTED), send
