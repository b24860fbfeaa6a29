"""Mission items as PX4 takes them (issue 9): the upload validator (mavlink/missions.resolve)
and the sequencer's DO_JUMP (flight/missions.py), pure, against README "Mission items"."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from tiltrotor_sitl.core.geodesy import Home, LocalGeodetic
from tiltrotor_sitl.flight import missions as seq
from tiltrotor_sitl.flight.limits import Limits
from tiltrotor_sitl.flight.params import FlightParams
from tiltrotor_sitl.flight.types import DO_JUMP, NAN3, NAV_WAYPOINT, MissionItem, PAYLOAD_COMMANDS
from tiltrotor_sitl.mavlink.missions import DECLINED, MissionError, RawItem, resolve

HOME = Home(47.397742, 8.545594, 488.0)
GEO = LocalGeodetic(HOME)
NAN = math.nan
RESULTS = set(M.enums["MAV_MISSION_RESULT"]) - {M.MAV_MISSION_RESULT_ENUM_END}
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def raw(seq_: int, command: int, frame: int = REL, p=(0.0, 0.0, 0.0, NAN), lat=HOME.lat_deg + 1e-4,
        lon=HOME.lon_deg, z=10.0) -> RawItem:
    return RawItem(seq_, frame, command, 0, 1, *p, lat, lon, z)


def check(items, prm: FlightParams | None = None):
    return resolve(items, GEO, HOME.alt_m, Limits(prm or FlightParams()).target)


def test_mavsdk_rtl_after_mission_with_nan_params_in_frame_mission_is_accepted():
    # what set_return_to_launch_after_mission appends: frame MISSION, every param NaN
    items = [raw(0, M.MAV_CMD_NAV_WAYPOINT, p=(NAN, NAN, NAN, NAN)),
             raw(1, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, (1.0, 10.0, -1.0, 0.0), 0, 0, NAN),
             raw(2, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_FRAME_MISSION, (NAN,) * 4, NAN, NAN, NAN)]
    out = check(items)
    assert [i.command for i in out] == [it.command for it in items]
    assert all(math.isnan(c) for c in out[2].position_enu_m)


def test_nan_latitude_longitude_altitude_keep_the_current_position():
    wp, = check([raw(0, M.MAV_CMD_NAV_WAYPOINT, lat=NAN, lon=NAN, z=NAN)])
    assert all(math.isnan(c) for c in wp.position_enu_m)
    wp, = check([raw(0, M.MAV_CMD_NAV_WAYPOINT, lat=NAN, lon=NAN, z=7.0)])
    assert math.isnan(wp.position_enu_m[0]) and wp.position_enu_m[2] == pytest.approx(7.0, abs=1e-6)


@pytest.mark.parametrize("command", PAYLOAD_COMMANDS)
def test_payload_items_are_accepted_in_frame_mission_and_flown_as_nothing(command):
    it, = check([raw(0, command, M.MAV_FRAME_MISSION, (1.0, 2.0, NAN, 4.0), 0, 0, 0)])
    assert it.command == command and all(math.isnan(c) for c in it.position_enu_m)


@pytest.mark.parametrize("command", sorted(DECLINED))
def test_declined_items_get_one_line_with_the_reason(command):
    with pytest.raises(MissionError) as exc:
        check([raw(0, M.MAV_CMD_NAV_TAKEOFF), raw(1, command)])
    assert exc.value.result == M.MAV_MISSION_UNSUPPORTED
    assert str(exc.value).startswith(f"Mission rejected: item 1: command {command} (") and "\n" not in str(exc.value)
    assert DECLINED[command] in str(exc.value)


@pytest.mark.parametrize("p, result", [((0.0, 1.0, 0, 0), M.MAV_MISSION_INVALID_PARAM1),   # to itself
                                       ((5.0, 1.0, 0, 0), M.MAV_MISSION_INVALID_PARAM1),   # no such item
                                       ((1.5, 1.0, 0, 0), M.MAV_MISSION_INVALID_PARAM1),
                                       ((1.0, -1.0, 0, 0), M.MAV_MISSION_INVALID_PARAM2),  # no "forever"
                                       ((1.0, 2.5, 0, 0), M.MAV_MISSION_INVALID_PARAM2),
                                       ((1.0, 1001.0, 0, 0), M.MAV_MISSION_INVALID_PARAM2)])
def test_a_do_jump_must_name_another_item_and_a_bounded_repeat(p, result):
    with pytest.raises(MissionError) as exc:
        check([raw(0, DO_JUMP, M.MAV_FRAME_MISSION, p), raw(1, M.MAV_CMD_NAV_WAYPOINT)])
    assert exc.value.result == result


def test_the_geofence_defaults_are_off_as_px4_and_apply_when_set():
    far = raw(0, M.MAV_CMD_NAV_WAYPOINT, lat=HOME.lat_deg + 0.01, z=300.0)  # 1.1 km north, 300 m up
    assert len(check([far])) == 1
    with pytest.raises(MissionError, match="GF_MAX_HOR_DIST = 500 m") as exc:
        check([far], FlightParams(max_horizontal_m=500.0))
    assert exc.value.result == M.MAV_MISSION_DENIED


COMMANDS = st.one_of(st.sampled_from(sorted(set(M.enums["MAV_CMD"]) - {M.MAV_CMD_ENUM_END})), st.integers(0, 65535))
FRAMES = st.integers(0, 255)
FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32), st.sampled_from([NAN, 0.0, 1.0, -1.0]))


@settings(max_examples=600, deadline=None)
@given(st.lists(st.tuples(COMMANDS, FRAMES, st.tuples(FLOATS, FLOATS, FLOATS, FLOATS), FLOATS, FLOATS, FLOATS),
                min_size=1, max_size=6))
def test_the_validator_never_raises_and_answers_a_mission_result(specs):
    items = [RawItem(i, f, c, 0, 1, *p, lat, lon, z) for i, (c, f, p, lat, lon, z) in enumerate(specs)]
    try:
        out = check(items)
    except MissionError as exc:
        assert exc.result in RESULTS and exc.result != M.MAV_MISSION_ACCEPTED
        assert str(exc).startswith("Mission rejected: item ") and "\n" not in str(exc)
        return
    assert len(out) == len(items)
    for it in out:  # what the sequencer gets: a finite position axis, or NaN (keep the vehicle's)
        assert all(math.isnan(c) or math.isfinite(c) for c in it.position_enu_m)


# ---------------------------------------------------------------- DO_JUMP in the sequencer (pure)
def _fly(items, limit=50, m: seq.Mission | None = None) -> list[int]:
    """The order the sequencer flies its position items in, each arrived at at once (airborne)."""
    m = m or seq.Mission(items=items)
    here = (0.0, 0.0, 5.0)
    flown, steps, t = [], m.begin(False, here, 2.5), 0
    while m.active and len(flown) < limit:
        if any(isinstance(s, seq.FlyTo) for s in steps):
            flown.append(m.current)
        t += 1_000_000
        steps = m.tick(t, True, False, here, 2.5)
    return flown


def wp(seq_: int) -> MissionItem:
    return MissionItem(seq_, NAV_WAYPOINT, (float(seq_), 0.0, 5.0))


def test_do_jump_repeats_its_span_the_repeat_count_then_goes_on():
    items = [wp(0), wp(1), MissionItem(2, DO_JUMP, NAN3, 0.0, 2.0), wp(3)]
    assert _fly(items) == [0, 1, 0, 1, 0, 1, 3]  # flown once, then repeated twice (PX4's repeat count)


def test_do_jump_repeat_zero_is_passed_and_a_restart_repeats_again():
    assert _fly([wp(0), MissionItem(1, DO_JUMP, NAN3, 0.0, 0.0), wp(2)]) == [0, 2]
    m = seq.Mission(items=[wp(0), MissionItem(1, DO_JUMP, NAN3, 0.0, 1.0), wp(2)])
    assert _fly(m.items, m=m) == [0, 0, 2]
    assert m.state == "done" and _fly(m.items, m=m) == [0, 0, 2]  # flown again: the counters start over


def test_set_current_while_flying_the_mission_flies_that_item_now():
    """MISSION_SET_CURRENT / DO_LAND_START in flight: PX4 flies the new current item at once
    (it used to only move the index, leaving the vehicle waiting in a LOITER_UNLIM)."""
    from support.flight_driver import Driver
    from tiltrotor_sitl.flight.types import NAV_LAND, NAV_LOITER_UNLIM, NAV_TAKEOFF
    d = Driver()
    d.fl.set_mission([MissionItem(0, NAV_TAKEOFF, (NAN, NAN, 3.0)), MissionItem(1, NAV_LOITER_UNLIM, (0.0, 0.0, 3.0)),
                      MissionItem(2, NAV_WAYPOINT, (4.0, 0.0, 3.0)), MissionItem(3, NAV_LAND, (4.0, 0.0, NAN))])
    assert d.do(d.fl.set_mode, "AUTO.MISSION").result == 0 and d.do(d.fl.arm).result == 0
    d.run_until(d.t + 15_000_000)
    assert d.fl.mission.current == 1 and d.fl.mission.state == "wait"  # loitering for ever
    assert d.do(d.fl.set_mission_current, 2).result == 0
    d.run_until(d.t + 40_000_000)
    assert not d.fl.armed and d.snap.position_enu_m[0] == pytest.approx(4.0, abs=0.3)  # flew 2, landed at 3
