"""MISSION_TYPE_FENCE and MISSION_TYPE_RALLY items -> flight.geofence (README "Geofence and
rally points").  The items travel by the mission protocol (``mavlink/missions.py``); this
module only checks them and resolves them to the local ENU frame.

Fence items (MAVLink's, as QGC and MAVSDK send them): NAV_FENCE_POLYGON_VERTEX_INCLUSION /
_EXCLUSION (param1 the polygon's vertex count, each vertex one item, in order),
NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION (param1 the radius), NAV_FENCE_RETURN_POINT (accepted
and kept for download; PX4 does not fly to it either).  Rally: NAV_RALLY_POINT (lat, lon,
altitude).  Positions are in a global frame; a fence's altitude is ignored (zones are
horizontal, as PX4's).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

from ..core.geodesy import LocalGeodetic
from ..flight.geofence import Fence, FenceZone

POLYGONS = {mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: True, mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False}
CIRCLES = {mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: True, mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: False}
GLOBAL_FRAMES = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
RELATIVE_FRAMES = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


class MissionError(ValueError):
    """A refused upload of any mission type: the MAV_MISSION_RESULT and the one-line reason
    (``mavlink/missions.py`` raises it for MISSION items too)."""

    def __init__(self, result: int, text: str):
        self.result = result
        super().__init__(text)


def _en(where: str, it, geo: LocalGeodetic) -> tuple[float, float]:
    if it.frame not in GLOBAL_FRAMES:
        raise MissionError(mav.MAV_MISSION_UNSUPPORTED_FRAME, f"{where}: frame {it.frame} is not supported "
                         "(use GLOBAL or GLOBAL_RELATIVE_ALT)")
    lat, lon = it.lat_deg, it.lon_deg
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
        raise MissionError(mav.MAV_MISSION_INVALID_PARAM5_X, f"{where}: bad latitude/longitude ({lat}, {lon})")
    e, n, _ = geo.geodetic_to_enu(lat, lon, geo.home.alt_m)
    return e, n


def resolve_fence(items, geo: LocalGeodetic) -> Fence:
    """The zones of a fence upload; raises MissionError(MAV_MISSION_RESULT, text)."""
    zones: list[FenceZone] = []
    k = 0
    while k < len(items):
        it = items[k]
        where = f"Fence rejected: item {it.seq}"
        if it.command in POLYGONS:
            count = it.param1
            if not (math.isfinite(count) and count == int(count) and 3 <= count <= len(items) - k):
                raise MissionError(mav.MAV_MISSION_INVALID_PARAM1, f"{where}: polygon of {count!r} vertices "
                                 f"(at least 3, all uploaded)")
            vertices = items[k:k + int(count)]
            if any(v.command != it.command or v.param1 != count for v in vertices):
                raise MissionError(mav.MAV_MISSION_INVALID, f"{where}: the polygon's {int(count)} vertices are "
                                 "not consecutive items of one kind")
            zones.append(FenceZone(POLYGONS[it.command], tuple(_en(f"Fence rejected: item {v.seq}", v, geo)
                                                                for v in vertices)))
            k += int(count)
            continue
        if it.command in CIRCLES:
            if not (math.isfinite(it.param1) and it.param1 > 0):
                raise MissionError(mav.MAV_MISSION_INVALID_PARAM1, f"{where}: circle radius {it.param1!r} m")
            zones.append(FenceZone(CIRCLES[it.command], center_en_m=_en(where, it, geo), radius_m=float(it.param1)))
        elif it.command == mav.MAV_CMD_NAV_FENCE_RETURN_POINT:
            _en(where, it, geo)  # checked, kept for download; PX4 does not fly to it
        else:
            raise MissionError(mav.MAV_MISSION_UNSUPPORTED, f"{where}: command {it.command} is not a fence item")
        k += 1
    return Fence(tuple(zones))


def resolve_rally(items, geo: LocalGeodetic, home_alt_m: float) -> tuple[tuple[float, float, float], ...]:
    """The rally points (ENU); raises MissionError(MAV_MISSION_RESULT, text)."""
    out = []
    for it in items:
        where = f"Rally points rejected: item {it.seq}"
        if it.command != mav.MAV_CMD_NAV_RALLY_POINT:
            raise MissionError(mav.MAV_MISSION_UNSUPPORTED, f"{where}: command {it.command} is not NAV_RALLY_POINT")
        e, n = _en(where, it, geo)
        if not math.isfinite(it.z) or abs(it.z) > 1e6:
            raise MissionError(mav.MAV_MISSION_INVALID_PARAM7, f"{where}: altitude is {it.z!r}")
        alt = it.z + (home_alt_m if it.frame in RELATIVE_FRAMES else 0.0)
        out.append((e, n, alt - home_alt_m))
    return tuple(out)
