"""The mission protocol (upload, download, clear) and mission items -> flight.MissionItem.

Upload: MISSION_COUNT -> we send MISSION_REQUEST_INT(0..n-1) -> the client sends
MISSION_ITEM_INT (MISSION_ITEM is accepted too) -> MISSION_ACK.  Download:
MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT/MISSION_REQUEST(seq) ->
MISSION_ITEM_INT/MISSION_ITEM -> the client's MISSION_ACK.  As PX4, home is not item 0.
Only the MISSION type is stored; FENCE and RALLY lists are empty (count 0) and uploads of
them are refused with MAV_MISSION_UNSUPPORTED.

The whole upload is validated before the flight logic sees it: supported commands
(TAKEOFF, WAYPOINT, LOITER_UNLIM, LOITER_TIME, LAND, RETURN_TO_LAUNCH, DO_CHANGE_SPEED),
global frames (GLOBAL[_INT], GLOBAL_RELATIVE_ALT[_INT]; MISSION for DO items), finite
coordinates, and targets within GF_MAX_HOR_DIST / GF_MAX_VER_DIST.  A refused upload
keeps the previous mission.

Retries are counted in *wall* time: they wait for the client process, which runs in wall
time; at ``--speedup max`` a simulation-time timeout would expire before any client could
answer.  (Everything the vehicle itself enforces, e.g. COM_OF_LOSS_T, is in simulation time.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

from ..flight.severity import Severity
from ..flight.types import MISSION_COMMANDS, MissionItem
from ..core.geodesy import LocalGeodetic

NAV_FRAMES = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
              mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
RELATIVE_FRAMES = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
RETRY_S = 0.5
MAX_RETRIES = 5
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


class MissionError(ValueError):
    def __init__(self, result: int, text: str):
        self.result = result
        super().__init__(text)


def resolve(items: list[RawItem], geo: LocalGeodetic, home_alt_m: float, limits_check) -> list[MissionItem]:
    """Validate and convert to the local ENU frame; raises MissionError(MAV_MISSION_RESULT, text)."""
    out = []
    for it in items:
        where = f"item {it.seq}"
        if it.command not in MISSION_COMMANDS:
            raise MissionError(mav.MAV_MISSION_UNSUPPORTED, f"Mission rejected: {where}: command {it.command} "
                               f"is not supported")
        for k, v in enumerate((it.param1, it.param2, it.param3)):
            if not math.isfinite(v) and not (it.command == mav.MAV_CMD_NAV_TAKEOFF and k == 0):
                raise MissionError(getattr(mav, f"MAV_MISSION_INVALID_PARAM{k + 1}"),
                                   f"Mission rejected: {where}: param{k + 1} is {v!r}")
        if it.command == mav.MAV_CMD_DO_CHANGE_SPEED:
            out.append(MissionItem(it.seq, it.command, (math.nan,) * 3, it.param1, it.param2, it.param3, it.param4,
                                   bool(it.autocontinue)))
            continue
        if it.frame not in NAV_FRAMES:
            raise MissionError(mav.MAV_MISSION_UNSUPPORTED_FRAME, f"Mission rejected: {where}: frame {it.frame} is "
                               f"not supported (use GLOBAL or GLOBAL_RELATIVE_ALT)")
        if not all(math.isfinite(v) for v in (it.lat_deg, it.lon_deg)) or \
                (it.lat_deg == 0.0) != (it.lon_deg == 0.0):
            raise MissionError(mav.MAV_MISSION_INVALID_PARAM5_X, f"Mission rejected: {where}: bad latitude/longitude "
                               f"({it.lat_deg}, {it.lon_deg})")
        if not math.isfinite(it.z):
            raise MissionError(mav.MAV_MISSION_INVALID_PARAM7, f"Mission rejected: {where}: altitude is {it.z!r}")
        alt = it.z + (home_alt_m if it.frame in RELATIVE_FRAMES else 0.0)
        if it.lat_deg == 0.0 and it.lon_deg == 0.0:  # PX4: no position = where the vehicle is
            _, _, u = geo.geodetic_to_enu(geo.home.lat_deg, geo.home.lon_deg, alt)
            enu = (math.nan, math.nan, u)
        else:
            enu = geo.geodetic_to_enu(it.lat_deg, it.lon_deg, alt)
        if it.command in (mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            enu = (enu[0], enu[1], math.nan)
        else:
            check = tuple(0.0 if math.isnan(c) else c for c in enu)
            why = limits_check(check)
            if why:
                raise MissionError(mav.MAV_MISSION_DENIED, f"Mission rejected: {where}: {why}")
        out.append(MissionItem(it.seq, it.command, enu, it.param1, it.param2, it.param3, it.param4,
                               bool(it.autocontinue)))
    return out


class MissionProtocol:
    """One vehicle's mission transfers (one upload at a time, like PX4)."""

    def __init__(self, endpoint):
        self.ep = endpoint
        self.items: list[RawItem] = []
        self._upload: dict | None = None

    # ---------------------------------------------------------------- messages
    def handle(self, link, msg, wall_s: float) -> None:
        t = msg.get_type()
        mtype = getattr(msg, "mission_type", 0)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "MISSION_REQUEST_LIST":
            count = len(self.items) if mtype == mav.MAV_MISSION_TYPE_MISSION else 0
            self.ep.reply(link, 44, src[0], src[1], count, mtype)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._send_item(link, src, msg.seq, mtype, as_int=(t == "MISSION_REQUEST_INT"))
        elif t == "MISSION_COUNT":
            self._start_upload(link, src, msg.count, mtype, wall_s)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(link, src, msg, wall_s)
        elif t == "MISSION_CLEAR_ALL":
            if mtype == mav.MAV_MISSION_TYPE_MISSION or mtype == mav.MAV_MISSION_TYPE_ALL:
                self.items = []
                self.ep.vehicle.set_mission([])
            self._ack(link, src, mav.MAV_MISSION_ACCEPTED, mtype)
        elif t == "MISSION_ACK":
            pass  # the end of a download; nothing to release
        elif t == "MISSION_SET_CURRENT":
            res = self.ep.vehicle.flight.set_mission_current(msg.seq)
            if res.text:
                self.ep.vehicle.say(res.severity, res.text)

    def _ack(self, link, src, result: int, mtype: int) -> None:
        self.ep.reply(link, 47, src[0], src[1], result, mtype)

    def _send_item(self, link, src, seq: int, mtype: int, as_int: bool) -> None:
        if mtype != mav.MAV_MISSION_TYPE_MISSION or not 0 <= seq < len(self.items):
            self._ack(link, src, mav.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        it = self.items[seq]
        cur = 1 if seq == self.ep.vehicle.mission_seq else 0
        if as_int:
            self.ep.reply(link, 73, src[0], src[1], it.seq, it.frame, it.command, cur, it.autocontinue, it.param1,
                          it.param2, it.param3, it.param4, int(round(it.lat_deg * 1e7)), int(round(it.lon_deg * 1e7)),
                          it.z, mtype)
        else:
            self.ep.reply(link, 39, src[0], src[1], it.seq, it.frame, it.command, cur, it.autocontinue, it.param1,
                          it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z, mtype)

    def _start_upload(self, link, src, count: int, mtype: int, wall_s: float) -> None:
        if mtype != mav.MAV_MISSION_TYPE_MISSION:
            if count == 0:
                self._ack(link, src, mav.MAV_MISSION_ACCEPTED, mtype)
            else:
                self._ack(link, src, mav.MAV_MISSION_UNSUPPORTED, mtype)
                self.ep.vehicle.say(Severity.WARNING, "Only MISSION items are supported (no geofence or rally points)")
            return
        if count == 0:
            self.items = []
            self.ep.vehicle.set_mission([])
            self._ack(link, src, mav.MAV_MISSION_ACCEPTED, mtype)
            return
        if count > MAX_MISSION_ITEMS:
            self.ep.vehicle.say(Severity.WARNING, f"Mission rejected: {count} items, at most {MAX_MISSION_ITEMS} fit")
            self._ack(link, src, mav.MAV_MISSION_NO_SPACE, mtype)
            return
        self._upload = {"link": link, "src": src, "count": count, "items": [], "wall": wall_s, "retries": 0}
        self._request(0)

    def _request(self, seq: int) -> None:
        u = self._upload
        self.ep.reply(u["link"], 51, u["src"][0], u["src"][1], seq, mav.MAV_MISSION_TYPE_MISSION)

    def _item(self, link, src, msg, wall_s: float) -> None:
        u = self._upload
        if u is None or src != u["src"]:
            self._ack(link, src, mav.MAV_MISSION_OPERATION_CANCELLED if u is None else mav.MAV_MISSION_DENIED,
                      getattr(msg, "mission_type", 0))
            return
        expected = len(u["items"])
        if msg.seq != expected:
            self._request(expected)  # out of sequence: ask again for the one we need
            return
        u["items"].append(RawItem.from_msg(msg))
        u["wall"], u["retries"] = wall_s, 0
        if len(u["items"]) < u["count"]:
            self._request(len(u["items"]))
            return
        self._upload = None
        v = self.ep.vehicle
        try:
            resolved = resolve(u["items"], v.geo, v.home.alt_m, v.flight.limits.target)
        except MissionError as exc:
            v.say(Severity.WARNING, str(exc))  # the reason first, then the refusal
            self._ack(link, src, exc.result, mav.MAV_MISSION_TYPE_MISSION)
            return
        self.items = u["items"]
        v.set_mission(resolved)
        self._ack(link, src, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)
        v.say(Severity.INFO, f"Mission accepted: {len(resolved)} items")

    @property
    def busy(self) -> bool:
        """An upload is in progress (its retries need :meth:`tick`)."""
        return self._upload is not None

    # ---------------------------------------------------------------- retries (wall time, see module doc)
    def tick(self, wall_s: float) -> None:
        u = self._upload
        if u is None or wall_s - u["wall"] < RETRY_S:
            return
        if u["retries"] >= MAX_RETRIES:
            self._upload = None
            self._ack(u["link"], u["src"], mav.MAV_MISSION_OPERATION_CANCELLED, mav.MAV_MISSION_TYPE_MISSION)
            self.ep.vehicle.say(Severity.WARNING, "Mission upload timed out")
            return
        u["retries"] += 1
        u["wall"] = wall_s
        self._request(len(u["items"]))
