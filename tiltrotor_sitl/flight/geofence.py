"""The geofence and the rally points, as PX4 has them (README "Geofence and rally points").

Pure: the zones are in the local ENU frame (metres from home; ``mavlink/missions.py`` resolves
the uploaded MISSION_TYPE_FENCE / MISSION_TYPE_RALLY items into them).

* **Zones** (PX4's ``Geofence::isInsidePolygonOrCircle``): the vehicle must be inside at least
  one inclusion zone, when there is one, and outside every exclusion zone.  Polygons and circles
  are horizontal; the altitude limit is GF_MAX_VER_DIST's.
* **The cylinder** GF_MAX_HOR_DIST / GF_MAX_VER_DIST around home (0 = off, PX4's default).
* **Breach** (:func:`breach`) while armed in the air, acted on once per breach with GF_ACTION's
  PX4 values (:class:`GeofenceAction`); back inside re-arms it.  PX4 checks at its navigator's
  rate; here every logic tick.
* **Rally points** (:func:`nearest_safe_point`): PX4's multicopter default RTL_TYPE = 0 returns
  to the closest safe landing point, home or a rally point; so does RTL here.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from ..core.snapshot import Snapshot
from .params import FlightParams
from .types import CRITICAL, FlightMode

M = FlightMode


class GeofenceAction(enum.IntEnum):
    """GF_ACTION, PX4's values (uORB GeofenceResult)."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RTL = 3
    TERMINATE = 4
    LAND = 5


@dataclass(frozen=True)
class FenceZone:
    """One inclusion or exclusion zone: a polygon (``vertices_en_m``, >= 3) or a circle."""

    inclusion: bool
    vertices_en_m: tuple[tuple[float, float], ...] = ()
    center_en_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.0

    def contains(self, e_m: float, n_m: float) -> bool:
        if not self.vertices_en_m:
            return math.hypot(e_m - self.center_en_m[0], n_m - self.center_en_m[1]) <= self.radius_m
        # ray casting (even-odd rule): count the edges a ray towards +east crosses
        inside = False
        v = self.vertices_en_m
        for (e1, n1), (e2, n2) in zip(v, v[1:] + v[:1]):
            if (n1 > n_m) != (n2 > n_m) and e_m < e1 + (n_m - n1) * (e2 - e1) / (n2 - n1):
                inside = not inside
        return inside

    @property
    def name(self) -> str:
        return ("inclusion " if self.inclusion else "exclusion ") + ("polygon" if self.vertices_en_m else "circle")


@dataclass(frozen=True)
class Fence:
    """The uploaded zones (none: only the GF_MAX_* cylinder applies)."""

    zones: tuple[FenceZone, ...] = ()

    def outside(self, e_m: float, n_m: float) -> str:
        """"" inside the zones, else which one is broken."""
        for k, z in enumerate(self.zones):
            if not z.inclusion and z.contains(e_m, n_m):
                return f"inside fence {k} ({z.name})"
        inclusions = [z for z in self.zones if z.inclusion]
        if inclusions and not any(z.contains(e_m, n_m) for z in inclusions):
            return "outside every inclusion fence"
        return ""


def breach(position_enu_m, fence: Fence, prm: FlightParams) -> str:
    """"" when the position keeps the geofence (zones and GF_MAX_* cylinder), else why not."""
    e, n, u = position_enu_m
    horizontal_m = math.hypot(e, n)
    if 0 < prm.max_horizontal_m < horizontal_m:
        return f"{horizontal_m:.1f} m from home, beyond GF_MAX_HOR_DIST = {prm.max_horizontal_m:g} m"
    if 0 < prm.max_altitude_m < u:
        return f"{u:.1f} m above home, beyond GF_MAX_VER_DIST = {prm.max_altitude_m:g} m"
    return fence.outside(e, n)


def nearest_safe_point(here_enu_m, rally_enu_m) -> tuple[tuple[float, float, float], int | None]:
    """RTL_TYPE 0: home (index None) or the horizontally closest rally point (its index)."""
    best, best_d, best_k = (0.0, 0.0, 0.0), math.hypot(here_enu_m[0], here_enu_m[1]), None
    for k, p in enumerate(rally_enu_m):
        d = math.hypot(here_enu_m[0] - p[0], here_enu_m[1] - p[1])
        if d < best_d:
            best, best_d, best_k = p, d, k
    return best, best_k


class GeofenceMixin:
    """A part of :class:`~tiltrotor_sitl.flight.logic.FlightLogic`: the breach watch and its action."""

    def set_fence(self, fence: Fence) -> None:
        self.fence = fence
        self.limits.fence = fence
        self._gf_breached = ""

    def set_rally_points(self, points_enu_m) -> None:
        self.rally_points_enu_m = tuple(points_enu_m)

    @property
    def geofence_enabled(self) -> bool:
        """A fence is configured (zones or a GF_MAX_* limit): SYS_STATUS' GEOFENCE bit is present."""
        prm = self.params
        return bool(self.fence.zones) or prm.max_horizontal_m > 0 or prm.max_altitude_m > 0

    @property
    def geofence_breached(self) -> bool:
        return bool(self._gf_breached)

    def _geofence_tick(self, t_us: int, snap: Snapshot) -> None:
        """Act on a breach once (GF_ACTION); re-armed when the vehicle is back inside."""
        if not self.armed or self._on_ground:
            self._gf_breached = ""
            return
        why = breach(snap.position_enu_m, self.fence, self.params)
        if not why or self._gf_breached:
            self._gf_breached = why
            return
        self._gf_breached = why
        action = GeofenceAction(self.params.geofence_action)
        what = {GeofenceAction.NONE: "", GeofenceAction.WARN: "", GeofenceAction.HOLD: "holding",
                GeofenceAction.RTL: "returning", GeofenceAction.TERMINATE: "flight termination",
                GeofenceAction.LAND: "landing"}[action]
        if action is GeofenceAction.NONE:
            return
        self._say(CRITICAL, f"Geofence breached: {why}" + (f"; {what} (GF_ACTION = {int(action)})" if what else ""))
        if action is GeofenceAction.HOLD and self.mode is not M.AUTO_LOITER:
            self._enter_mode(t_us, snap, M.AUTO_LOITER, announce=False)
        elif action is GeofenceAction.RTL and self.mode is not M.AUTO_RTL:
            self._enter_mode(t_us, snap, M.AUTO_RTL, announce=False)
        elif action is GeofenceAction.LAND and self.mode is not M.AUTO_LAND:
            self._enter_mode(t_us, snap, M.AUTO_LAND, announce=False)
        elif action is GeofenceAction.TERMINATE:
            self.disarm(t_us, snap, force=True, reason="geofence: flight termination")
