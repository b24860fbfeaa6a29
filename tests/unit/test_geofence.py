"""The geofence and rally points (flight/geofence.py, mavlink/fence_items.py), pure, against
README "Geofence and rally points": PX4's zone rules, GF_ACTION per value, RTL_TYPE 0."""

from __future__ import annotations

import math

import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from support.flight_driver import Driver
from tiltrotor_sitl.core.geodesy import Home, LocalGeodetic
from tiltrotor_sitl.flight.geofence import Fence, FenceZone, GeofenceAction, breach, nearest_safe_point
from tiltrotor_sitl.flight.params import FlightParams
from tiltrotor_sitl.flight.types import NAN3, Setpoint
from tiltrotor_sitl.mavlink.fence_items import resolve_fence, resolve_rally
from tiltrotor_sitl.mavlink.missions import MissionError, RawItem

SQUARE = FenceZone(True, ((-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0)))
HOLE = FenceZone(False, center_en_m=(5.0, 5.0), radius_m=2.0)
PRM = FlightParams()
HOME = Home()
GEO = LocalGeodetic(HOME)


@pytest.mark.parametrize("en, why", [((0.0, 0.0), ""), ((9.9, -9.9), ""), ((10.5, 0.0), "outside every inclusion"),
                                     ((5.0, 5.5), "inside fence 1 (exclusion circle)"), ((5.0, 8.0), "")])
def test_inside_an_inclusion_and_outside_every_exclusion(en, why):
    got = breach((*en, 3.0), Fence((SQUARE, HOLE)), PRM)
    assert (got == "") == (why == "") and why in got


def test_no_zones_and_gf_max_zero_is_no_fence_and_the_cylinder_applies_when_set():
    assert breach((5000.0, 0.0, 900.0), Fence(), PRM) == ""
    assert "GF_MAX_HOR_DIST = 100" in breach((101.0, 0.0, 3.0), Fence(), FlightParams(max_horizontal_m=100.0))
    assert "GF_MAX_VER_DIST = 50" in breach((0.0, 0.0, 51.0), Fence(), FlightParams(max_altitude_m=50.0))


@settings(max_examples=300, deadline=None)
@given(st.floats(-30, 30), st.floats(-30, 30), st.floats(1, 20))
def test_a_circle_and_the_polygon_of_its_square_agree_where_they_must(e, n, r):
    circle = FenceZone(True, center_en_m=(0.0, 0.0), radius_m=r)
    square = FenceZone(True, ((-r, -r), (r, -r), (r, r), (-r, r)))
    assert circle.contains(e, n) == (math.hypot(e, n) <= r)
    assert square.contains(e, n) == (abs(e) < r and abs(n) < r) or abs(abs(e) - r) < 1e-9 or abs(abs(n) - r) < 1e-9


def test_rtl_type_0_goes_to_the_closest_of_home_and_the_rally_points():
    rally = ((30.0, 0.0, 10.0), (0.0, -40.0, 5.0))
    assert nearest_safe_point((25.0, 0.0, 8.0), rally) == ((30.0, 0.0, 10.0), 0)
    assert nearest_safe_point((2.0, -5.0, 8.0), rally) == ((0.0, 0.0, 0.0), None)
    assert nearest_safe_point((0.0, -30.0, 8.0), rally) == ((0.0, -40.0, 5.0), 1)


def _breach_with(action: GeofenceAction) -> Driver:
    """Hover at 3 m in OFFBOARD inside a 10 m square, then a setpoint 20 m east: past the fence."""
    d = Driver(params=FlightParams(geofence_action=int(action)))
    d.fl.set_fence(Fence((SQUARE,)))
    assert d.do(d.fl.arm).result == 0
    assert d.do(d.fl.takeoff, 3.0).result == 0
    d.run_until(d.t + 8_000_000)
    x, y, z = d.snap.position_enu_m
    d.do(d.fl.offboard_setpoint, Setpoint((x, y, z), NAN3, NAN3))
    assert d.do(d.fl.set_mode, "OFFBOARD").result == 0
    t0 = d.t
    while d.t < t0 + 20_000_000 and d.fl.mode == "OFFBOARD":
        d.do(d.fl.offboard_setpoint, Setpoint((20.0, 0.0, 3.0), NAN3, NAN3))
        d.run_until(d.t + 100_000)
    return d


@pytest.mark.parametrize("action, mode", [(GeofenceAction.HOLD, "AUTO.LOITER"), (GeofenceAction.RTL, "AUTO.RTL"),
                                          (GeofenceAction.LAND, "AUTO.LAND")])
def test_a_breach_switches_mode_as_gf_action_says(action, mode):
    d = _breach_with(action)
    assert d.fl.mode == mode and d.fl.geofence_breached
    assert any(sev == 2 and "Geofence breached: outside every inclusion fence" in t for sev, t in d.texts), d.texts
    assert 10.0 < d.snap.position_enu_m[0] < 15.0  # acted on at the fence, not at the 20 m target


def test_gf_action_warn_only_says_it_none_does_nothing_terminate_disarms():
    d = _breach_with(GeofenceAction.WARN)
    assert any("Geofence breached" in t for _, t in d.texts) and d.fl.mode == "OFFBOARD"
    d = _breach_with(GeofenceAction.NONE)
    assert not any("Geofence" in t for _, t in d.texts) and d.fl.mode == "OFFBOARD"
    d = _breach_with(GeofenceAction.TERMINATE)
    assert not d.fl.armed and any("flight termination" in t for _, t in d.texts)


def test_gf_action_is_one_of_px4s_values():
    with pytest.raises(Exception, match="GF_ACTION"):
        FlightParams(geofence_action=6)


# ---------------------------------------------------------------- the items (mavlink/fence_items.py)
def _vertex(seq, cmd, count, de, dn, frame=M.MAV_FRAME_GLOBAL_INT) -> RawItem:
    lat, lon, _ = pymap3d.enu2geodetic(de, dn, 0.0, HOME.lat_deg, HOME.lon_deg, HOME.alt_m)
    return RawItem(seq, frame, cmd, 0, 1, float(count), 0.0, 0.0, 0.0, lat, lon, 0.0)


def test_fence_items_resolve_to_zones_in_enu():
    inc = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    items = [_vertex(i, inc, 4, *v) for i, v in enumerate(((-10, -10), (10, -10), (10, 10), (-10, 10)))]
    items.append(_vertex(4, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 2.0, 5, 5))
    fence = resolve_fence(items, GEO)
    assert [z.name for z in fence.zones] == ["inclusion polygon", "exclusion circle"]
    assert fence.zones[0].vertices_en_m[2] == pytest.approx((10.0, 10.0), abs=0.01)
    assert fence.zones[1].radius_m == 2.0 and fence.zones[1].center_en_m == pytest.approx((5.0, 5.0), abs=0.01)


@pytest.mark.parametrize("items, result", [
    ([_vertex(0, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 2, 0, 0),
      _vertex(1, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 2, 1, 0)], M.MAV_MISSION_INVALID_PARAM1),
    ([_vertex(0, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 3, 0, 0),
      _vertex(1, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, 3, 1, 0),
      _vertex(2, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 3, 1, 1)], M.MAV_MISSION_INVALID),
    ([_vertex(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0.0, 0, 0)], M.MAV_MISSION_INVALID_PARAM1),
    ([_vertex(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 5.0, 0, 0, frame=M.MAV_FRAME_LOCAL_NED)],
     M.MAV_MISSION_UNSUPPORTED_FRAME),
    ([_vertex(0, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0)], M.MAV_MISSION_UNSUPPORTED),
])
def test_bad_fence_uploads_get_a_mission_result_and_one_line(items, result):
    with pytest.raises(MissionError) as exc:
        resolve_fence(items, GEO)
    assert exc.value.result == result and str(exc.value).startswith("Fence rejected: item ")


def test_rally_points_resolve_relative_to_home():
    p = _vertex(0, M.MAV_CMD_NAV_RALLY_POINT, 0, 30, 0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    p = RawItem(p.seq, p.frame, p.command, 0, 1, 0.0, 0.0, 0.0, 0.0, p.lat_deg, p.lon_deg, 10.0)  # 10 m up
    (e, n, u), = resolve_rally([p], GEO, HOME.alt_m)
    assert (e, n, u) == pytest.approx((30.0, 0.0, 10.0), abs=0.01)
    with pytest.raises(MissionError, match="not NAV_RALLY_POINT"):
        resolve_rally([_vertex(0, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0)], GEO, HOME.alt_m)


FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32), st.sampled_from([math.nan, 0.0, 3.0, 4.0]))


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([5000, 5001, 5002, 5003, 5004, 5100, 16, 0]), st.integers(0, 255),
                          FLOATS, FLOATS, FLOATS, FLOATS), min_size=1, max_size=8))
def test_fence_and_rally_validators_never_raise_and_answer_a_mission_result(specs):
    results = set(M.enums["MAV_MISSION_RESULT"]) - {M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_RESULT_ENUM_END}
    items = [RawItem(i, f, c, 0, 1, p1, 0.0, 0.0, 0.0, lat, lon, z) for i, (c, f, p1, lat, lon, z) in enumerate(specs)]
    for check in (lambda: resolve_fence(items, GEO), lambda: resolve_rally(items, GEO, HOME.alt_m)):
        try:
            out = check()
        except MissionError as exc:
            assert exc.result in results and "\n" not in str(exc)
            continue
        zones = out.zones if isinstance(out, Fence) else ()
        for z in zones:  # what the breach check gets: finite geometry
            assert all(math.isfinite(c) for v in z.vertices_en_m for c in v) and math.isfinite(z.radius_m)
