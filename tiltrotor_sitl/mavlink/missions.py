"""The mission protocol (upload, download, clear) and mission items -> flight.MissionItem.

Upload: MISSION_COUNT -> we send MISSION_REQUEST_INT(0..n-1) -> the client sends
MISSION_ITEM_INT (MISSION_ITEM is accepted too) -> MISSION_ACK.  Download:
MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT/MISSION_REQUEST(seq) ->
MISSION_ITEM_INT/MISSION_ITEM -> the client's MISSION_ACK.  As PX4, home is not item 0.
The MISSION, FENCE and RALLY types are stored and downloadable, each validated whole on
upload (fence and rally items: ``mavlink/fence_items.py``); another type is refused
MAV_MISSION_UNSUPPORTED.

The whole upload is validated before the flight logic sees it (:func:`resolve`, README
"Mission items" is the table): the commands flown, the payload items accepted and passed, the
declined ones with their reason (DECLINED); NaN = default in used params, unused params
ignored; global frames for position items, any frame for the others; targets within
GF_MAX_HOR_DIST / GF_MAX_VER_DIST (0 = off).  A refused upload keeps the previous mission.

Retries are counted in *wall* time: they wait for the client process, which runs in wall
time; at ``--speedup max`` a simulation-time timeout would expire before any client could
answer.  (Everything the vehicle itself enforces, e.g. COM_OF_LOSS_T, is in simulation time.)
The timing is PX4's (``mavlink_mission.h``: MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT 250 ms,
MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT 5 s): the item still missing is asked for again every
:data:`RETRY_S`, and the upload is cancelled (MISSION_ACK OPERATION_CANCELLED and a STATUSTEXT)
once :data:`PROTOCOL_TIMEOUT_S` pass with nothing received.  As in PX4, a repeat of the item
just stored (the answer to a request sent again while the first answer was on its way) is
ignored, so a slow client's duplicates do not breed more requests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

from ..flight.severity import Severity
from ..flight.types import (DO_CHANGE_SPEED, DO_JUMP, DO_LAND_START, MISSION_COMMANDS, NAN3, NAV_LAND,
                            NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF, NAV_WAYPOINT,
                            PAYLOAD_COMMANDS, MissionItem)
from ..core.geodesy import LocalGeodetic
from ..flight.geofence import Fence
from .fence_items import MissionError, resolve_fence, resolve_rally

NAV_FRAMES = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
              mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
RELATIVE_FRAMES = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
#: wall seconds between requests for the item still missing (PX4: 250 ms)
RETRY_S = 0.25
#: wall seconds with nothing received before an upload is cancelled (PX4: 5 s)
PROTOCOL_TIMEOUT_S = 5.0
#: the most mission items one upload may hold (a resource bound: an upload is kept in memory
#: and a mission is flown item by item).  PX4 stores up to ~2000 on a NuttX board and fewer
#: on small ones; 1000 covers any hand-made or QGC SimpleItem mission, and a larger
#: MISSION_COUNT is answered MAV_MISSION_NO_SPACE with a STATUSTEXT, as PX4 does.
MAX_MISSION_ITEMS = 1000


@dataclass(frozen=True)
class RawItem:
    """A mission item as the client sent it (what a download returns), with lat/lon in degrees."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    lat_deg: float
    lon_deg: float
    z: float

    @staticmethod
    def from_msg(msg) -> "RawItem":
        if msg.get_type() == "MISSION_ITEM_INT":
            lat, lon = msg.x * 1e-7, msg.y * 1e-7
        else:
            lat, lon = float(msg.x), float(msg.y)
        return RawItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                       msg.param3, msg.param4, lat, lon, msg.z)


#: the params (1-based) each item uses; NaN in a used param means "the default" (PX4, MAVLink:
#: "NaN ... to indicate optional/default values"), an infinite one is refused; the params an
#: item does not use are ignored whatever they hold (MAVSDK sends NaN there)
USED_PARAMS = {
    NAV_WAYPOINT: (1, 2, 4), NAV_LOITER_UNLIM: (4,), NAV_LOITER_TIME: (1, 4), NAV_RETURN_TO_LAUNCH: (),
    NAV_LAND: (4,), NAV_TAKEOFF: (4,), DO_JUMP: (1, 2), DO_CHANGE_SPEED: (2,), DO_LAND_START: (),
}
#: the items flown to a position (param5-7); the others ignore their frame and position
POSITION_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF)
#: the most repeats one DO_JUMP may ask for (a bound: a mission ends; PX4 counts in uint16)
MAX_JUMP_REPEAT = 1000
#: PX4 items the vehicle declines, with the one-line reason (README "Mission items")
DECLINED = {
    mav.MAV_CMD_NAV_LOITER_TURNS: "loiter circles are not flown (a multicopter stop-and-go sequencer)",
    mav.MAV_CMD_NAV_LOITER_TO_ALT: "loiter circles are not flown (a multicopter stop-and-go sequencer)",
    mav.MAV_CMD_NAV_DELAY: "NAV_DELAY is not supported (use a waypoint's hold time, param1)",
    mav.MAV_CMD_NAV_VTOL_TAKEOFF: "VTOL items need a fixed-wing mode the vehicle does not have",
    mav.MAV_CMD_NAV_VTOL_LAND: "VTOL items need a fixed-wing mode the vehicle does not have",
    mav.MAV_CMD_DO_VTOL_TRANSITION: "VTOL items need a fixed-wing mode the vehicle does not have",
    mav.MAV_CMD_DO_SET_SERVO: "the vehicle has no servo outputs to set",
    mav.MAV_CMD_DO_SET_ACTUATOR: "the vehicle has no actuator outputs to set",
    mav.MAV_CMD_DO_WINCH: "the vehicle has no winch",
    mav.MAV_CMD_DO_GRIPPER: "the vehicle has no gripper",
    mav.MAV_CMD_CONDITION_DELAY: "CONDITION_* items are not supported (the sequencer moves on by position and time only)",
    mav.MAV_CMD_CONDITION_DISTANCE: "CONDITION_* items are not supported (the sequencer moves on by position and time only)",
}


def _command_name(command: int) -> str:
    """MAVLink's name for a command (``NAV_WAYPOINT``), or "" when it has none."""
    entry = mav.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None and command != mav.MAV_CMD_ENUM_END else ""


def _bad_param(where: str, k: int, v: float) -> MissionError:
    return MissionError(getattr(mav, f"MAV_MISSION_INVALID_PARAM{k}"), f"Mission rejected: {where}: param{k} is {v!r}")


def _check_jump(where: str, it: RawItem, count: int) -> None:
    """DO_JUMP: param1 an item of this mission other than itself, param2 a whole repeat count."""
    target, repeat = it.param1, it.param2
    if not (math.isfinite(target) and target == int(target) and 0 <= target < count and target != it.seq):
        raise MissionError(mav.MAV_MISSION_INVALID_PARAM1, f"Mission rejected: {where}: DO_JUMP to {target!r} "
                           f"is not another item of the {count}")
    if not (math.isfinite(repeat) and repeat == int(repeat) and 0 <= repeat <= MAX_JUMP_REPEAT):
        raise MissionError(mav.MAV_MISSION_INVALID_PARAM2, f"Mission rejected: {where}: DO_JUMP repeat {repeat!r} "
                           f"is not a whole number in 0..{MAX_JUMP_REPEAT}")


def _position(where: str, it: RawItem, geo: LocalGeodetic, home_alt_m: float) -> tuple[float, float, float]:
    """param5-7 -> ENU; NaN (or 0, 0) lat/lon and NaN altitude keep the vehicle's (PX4)."""
    if it.frame not in NAV_FRAMES:
        raise MissionError(mav.MAV_MISSION_UNSUPPORTED_FRAME, f"Mission rejected: {where}: frame {it.frame} is "
                           f"not supported for {_command_name(it.command)} (use GLOBAL or GLOBAL_RELATIVE_ALT)")
    lat, lon = it.lat_deg, it.lon_deg
    keep = (math.isnan(lat) and math.isnan(lon)) or (lat == 0.0 and lon == 0.0)
    if not keep and not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0
                         and lat != 0.0 and lon != 0.0):
        raise MissionError(mav.MAV_MISSION_INVALID_PARAM5_X, f"Mission rejected: {where}: bad latitude/longitude "
                           f"({lat}, {lon})")
    if math.isinf(it.z) or abs(it.z) > 1e6:
        raise MissionError(mav.MAV_MISSION_INVALID_PARAM7, f"Mission rejected: {where}: altitude is {it.z!r}")
    alt = it.z + (home_alt_m if it.frame in RELATIVE_FRAMES else 0.0)
    if math.isnan(alt):
        alt = home_alt_m
    e, n, u = geo.geodetic_to_enu(geo.home.lat_deg if keep else lat, geo.home.lon_deg if keep else lon, alt)
    return (math.nan if keep else e, math.nan if keep else n, math.nan if math.isnan(it.z) else u)


def resolve(items: list[RawItem], geo: LocalGeodetic, home_alt_m: float, limits_check) -> list[MissionItem]:
    """Validate and convert to the local ENU frame; raises MissionError(MAV_MISSION_RESULT, text).

    What is accepted, and why, is README "Mission items": PX4's rules where the vehicle flies
    the item, a one-line refusal where it declines."""
    out = []
    for it in items:
        where = f"item {it.seq}"
        if it.command in DECLINED:
            raise MissionError(mav.MAV_MISSION_UNSUPPORTED, f"Mission rejected: {where}: command {it.command} "
                               f"({_command_name(it.command)}): {DECLINED[it.command]}")
        if it.command in PAYLOAD_COMMANDS:  # accepted and passed: no payload (flight/types.py PayloadCommand)
            out.append(MissionItem(it.seq, it.command, NAN3, autocontinue=bool(it.autocontinue)))
            continue
        if it.command not in MISSION_COMMANDS:
            name = _command_name(it.command)
            raise MissionError(mav.MAV_MISSION_UNSUPPORTED, f"Mission rejected: {where}: command {it.command} "
                               f"is not supported" + (f" ({name})" if name else ""))
        params = (it.param1, it.param2, it.param3, it.param4)
        for k in USED_PARAMS[it.command]:
            if math.isinf(params[k - 1]):
                raise _bad_param(where, k, params[k - 1])
        if it.command == DO_JUMP:
            _check_jump(where, it, len(items))
        enu = NAN3
        if it.command in POSITION_COMMANDS:
            enu = _position(where, it, geo, home_alt_m)
            if it.command == NAV_LAND:
                enu = (enu[0], enu[1], math.nan)
            else:
                why = limits_check(tuple(0.0 if math.isnan(c) else c for c in enu))
                if why:
                    raise MissionError(mav.MAV_MISSION_DENIED, f"Mission rejected: {where}: {why}")
        out.append(MissionItem(it.seq, it.command, enu, *params, bool(it.autocontinue)))
    return out


#: the mission types stored (MAV_MISSION_TYPE_ALL is only for MISSION_CLEAR_ALL)
TYPES = (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY)
NOUN = {mav.MAV_MISSION_TYPE_MISSION: "Mission", mav.MAV_MISSION_TYPE_FENCE: "Fence",
        mav.MAV_MISSION_TYPE_RALLY: "Rally points"}


class MissionProtocol:
    """One vehicle's mission, fence and rally transfers (one upload at a time, like PX4)."""

    def __init__(self, endpoint):
        self.ep = endpoint
        #: what a download returns, per mission type (the raw items as the client sent them)
        self.lists: dict[int, list[RawItem]] = {t: [] for t in TYPES}
        self._upload: dict | None = None
        #: the last finished upload (src, mission type, count, result): a repeat of its last item
        #: (the client answered a retried request twice) gets that ACK again, as PX4 does
        self._done: tuple | None = None

    @property
    def items(self) -> list[RawItem]:
        return self.lists[mav.MAV_MISSION_TYPE_MISSION]

    # ---------------------------------------------------------------- messages
    def handle(self, link, msg, wall_s: float) -> None:
        t = msg.get_type()
        mtype = getattr(msg, "mission_type", 0)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "MISSION_REQUEST_LIST":
            self.ep.reply(link, 44, src[0], src[1], len(self.lists.get(mtype, ())), mtype)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._send_item(link, src, msg.seq, mtype, as_int=(t == "MISSION_REQUEST_INT"))
        elif t == "MISSION_COUNT":
            self._start_upload(link, src, msg.count, mtype, wall_s)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(link, src, msg, wall_s)
        elif t == "MISSION_CLEAR_ALL":
            if mtype not in TYPES and mtype != mav.MAV_MISSION_TYPE_ALL:
                self._ack(link, src, mav.MAV_MISSION_UNSUPPORTED, mtype)
                return
            for kind in TYPES:
                if mtype in (kind, mav.MAV_MISSION_TYPE_ALL):
                    self._store(kind, [], [] if kind == mav.MAV_MISSION_TYPE_MISSION else None)
            self._ack(link, src, mav.MAV_MISSION_ACCEPTED, mtype)
        elif t == "MISSION_ACK":
            pass  # the end of a download; nothing to release
        elif t == "MISSION_SET_CURRENT":
            v = self.ep.vehicle
            res = v.flight.set_mission_current(v.t_us, v.snapshot, msg.seq)
            if res.text:
                self.ep.vehicle.say(res.severity, res.text)

    def _ack(self, link, src, result: int, mtype: int) -> None:
        self.ep.reply(link, 47, src[0], src[1], result, mtype)

    def _send_item(self, link, src, seq: int, mtype: int, as_int: bool) -> None:
        items = self.lists.get(mtype, [])
        if not 0 <= seq < len(items):
            self._ack(link, src, mav.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        it = items[seq]
        cur = 1 if mtype == mav.MAV_MISSION_TYPE_MISSION and seq == self.ep.vehicle.mission_seq else 0
        if as_int:
            self.ep.reply(link, 73, src[0], src[1], it.seq, it.frame, it.command, cur, it.autocontinue, it.param1,
                          it.param2, it.param3, it.param4, _deg_e7(it.lat_deg), _deg_e7(it.lon_deg), it.z, mtype)
        else:
            self.ep.reply(link, 39, src[0], src[1], it.seq, it.frame, it.command, cur, it.autocontinue, it.param1,
                          it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z, mtype)

    def _store(self, mtype: int, raw: list[RawItem], resolved) -> None:
        """Keep an accepted upload (or a clear) and hand it to the flight logic."""
        self.lists[mtype] = raw
        flight = self.ep.vehicle.flight
        if mtype == mav.MAV_MISSION_TYPE_MISSION:
            self.ep.vehicle.set_mission(resolved or [])
        elif mtype == mav.MAV_MISSION_TYPE_FENCE:
            flight.set_fence(resolved or Fence())
        else:
            flight.set_rally_points(resolved or ())

    def _start_upload(self, link, src, count: int, mtype: int, wall_s: float) -> None:
        if mtype not in TYPES:
            self._ack(link, src, mav.MAV_MISSION_UNSUPPORTED, mtype)
            self.ep.vehicle.say(Severity.WARNING, f"Mission type {mtype} is not supported (MISSION, FENCE, RALLY)")
            return
        if count == 0:
            self._store(mtype, [], None)
            self._ack(link, src, mav.MAV_MISSION_ACCEPTED, mtype)
            return
        if count > MAX_MISSION_ITEMS:
            self.ep.vehicle.say(Severity.WARNING, f"{NOUN[mtype]} rejected: {count} items, at most "
                                                  f"{MAX_MISSION_ITEMS} fit")
            self._ack(link, src, mav.MAV_MISSION_NO_SPACE, mtype)
            return
        self._done = None
        self._upload = {"link": link, "src": src, "count": count, "items": [], "heard": wall_s, "asked": wall_s,
                        "type": mtype}
        self._request(0)

    def _request(self, seq: int) -> None:
        u = self._upload
        self.ep.reply(u["link"], 51, u["src"][0], u["src"][1], seq, u["type"])

    def _resolve(self, mtype: int, items: list[RawItem]):
        v = self.ep.vehicle
        if mtype == mav.MAV_MISSION_TYPE_MISSION:
            return resolve(items, v.geo, v.home.alt_m, v.flight.limits.target)
        if mtype == mav.MAV_MISSION_TYPE_FENCE:
            return resolve_fence(items, v.geo)
        return resolve_rally(items, v.geo, v.home.alt_m)

    def _item(self, link, src, msg, wall_s: float) -> None:
        u = self._upload
        mtype = getattr(msg, "mission_type", 0)
        done = self._done
        if u is None and done is not None and done[:2] == (src, mtype) and msg.seq == done[2] - 1:
            self._ack(link, src, done[3], mtype)  # a duplicate of the last item: the same verdict
            return
        if u is None or src != u["src"] or mtype != u["type"]:
            self._ack(link, src, mav.MAV_MISSION_OPERATION_CANCELLED if u is None else mav.MAV_MISSION_DENIED, mtype)
            return
        expected = len(u["items"])
        u["heard"] = wall_s
        if msg.seq == expected - 1:
            return  # a repeat of the item just stored (module doc): the next one is already asked for
        if msg.seq != expected:
            self._request(expected)  # out of sequence: ask again for the one we need
            u["asked"] = wall_s
            return
        u["items"].append(RawItem.from_msg(msg))
        if len(u["items"]) < u["count"]:
            self._request(len(u["items"]))
            u["asked"] = wall_s
            return
        self._upload = None
        v = self.ep.vehicle
        try:
            resolved = self._resolve(mtype, u["items"])
        except MissionError as exc:
            v.say(Severity.WARNING, str(exc))  # the reason first, then the refusal
            self._done = (src, mtype, u["count"], exc.result)
            self._ack(link, src, exc.result, mtype)
            return
        self._done = (src, mtype, u["count"], mav.MAV_MISSION_ACCEPTED)
        self._store(mtype, u["items"], resolved)
        self._ack(link, src, mav.MAV_MISSION_ACCEPTED, mtype)
        v.say(Severity.INFO, f"{NOUN[mtype]} accepted: {len(u['items'])} items")

    @property
    def busy(self) -> bool:
        """An upload is in progress (its retries need :meth:`tick`)."""
        return self._upload is not None

    # ---------------------------------------------------------------- retries (wall time, see module doc)
    def tick(self, wall_s: float) -> None:
        u = self._upload
        if u is None:
            return
        if wall_s - u["heard"] >= PROTOCOL_TIMEOUT_S:
            self._upload = None
            self._ack(u["link"], u["src"], mav.MAV_MISSION_OPERATION_CANCELLED, u["type"])
            self.ep.vehicle.say(Severity.WARNING, f"{NOUN[u['type']]} upload timed out")
            return
        if wall_s - u["asked"] < RETRY_S:
            return
        u["asked"] = wall_s
        self._request(len(u["items"]))


def _deg_e7(deg: float) -> int:
    """MISSION_ITEM_INT's x/y (degrees * 1e7); a NaN position (keep the current one) goes back as 0."""
    return int(round(deg * 1e7)) if math.isfinite(deg) else 0
