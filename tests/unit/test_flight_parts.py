"""The flight logic's collaborators on their own: limits (ENU), the offboard converter (every
MAVLink local frame and type_mask group), and the mission sequencer's decisions."""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace

import pytest
from hypothesis import given, settings, strategies as st
from pymavlink.dialects.v20 import common as mav

from tiltrotor_sitl.core import frames
from tiltrotor_sitl.core.events import SegmentReference
from tiltrotor_sitl.flight import missions as seq
from tiltrotor_sitl.flight.limits import Limits
from tiltrotor_sitl.flight.missions import Mission
from tiltrotor_sitl.flight.offboard import VELOCITY_REBASE_M, reference_from_setpoint
from tiltrotor_sitl.flight.params import FlightParams
from tiltrotor_sitl.flight.types import (DO_CHANGE_SPEED, NAV_LAND, NAV_LOITER_UNLIM, NAV_TAKEOFF, NAV_WAYPOINT,
                                         MissionItem, MissionState, Setpoint)
from tiltrotor_sitl.mavlink import setpoints

NAN = math.nan
NAN3 = (NAN,) * 3
#: the geofence set explicitly (PX4's defaults are 0 = off): the checks below need a limit to cross
PRM = FlightParams(max_horizontal_m=500.0, max_altitude_m=120.0)
LIMITS = Limits(PRM)


# ====================================================================== limits
def _old_ned_check(prm: FlightParams, pos, vel, acc, yaw, rate) -> str:
    """The setpoint check as it was written in NED before the limits moved to ENU (the oracle)."""
    used = [c for c in (*pos, *vel, *acc) if not math.isnan(c)]
    if not used:
        return "no position"
    if any(not math.isfinite(c) for c in used):
        return "infinite"
    if not all(math.isnan(c) for c in pos):
        n = 0.0 if math.isnan(pos[0]) else pos[0]
        e = 0.0 if math.isnan(pos[1]) else pos[1]
        if math.hypot(n, e) > prm.max_horizontal_m:
            return "GF_MAX_HOR_DIST"
        if not math.isnan(pos[2]):
            if -pos[2] > prm.max_altitude_m:
                return "GF_MAX_VER_DIST"
            if pos[2] > 1e-6:
                return "below the ground"
    vn, ve, vd = (0.0 if math.isnan(c) else c for c in vel)
    if math.hypot(vn, ve) > prm.xy_vel_max_m_s:
        return "MPC_XY_VEL_MAX"
    if -vd > prm.z_vel_max_up_m_s:
        return "MPC_Z_VEL_MAX_UP"
    if vd > prm.z_vel_max_down_m_s:
        return "MPC_Z_VEL_MAX_DN"
    an, ae, ad = (0.0 if math.isnan(c) else c for c in acc)
    if math.sqrt(an * an + ae * ae + ad * ad) > prm.acc_max_m_s2:
        return "MPC_ACC_HOR_MAX"
    if math.isinf(yaw):
        return "yaw is infinite"
    if not math.isnan(rate) and (not math.isfinite(rate) or abs(rate) > prm.yaw_rate_max_rad_s):
        return "MC_YAWRATE_MAX"
    return ""


def _field(lo: float, hi: float):
    return st.one_of(st.just(NAN), st.floats(lo, hi), st.sampled_from([math.inf, -math.inf, 0.0, 1e-6, -1e-6]))


_vec = lambda lo, hi: st.tuples(_field(lo, hi), _field(lo, hi), _field(lo, hi))  # noqa: E731


@settings(max_examples=400, deadline=None)
@given(pos=_vec(-700, 700), vel=_vec(-15, 15), acc=_vec(-8, 8), yaw=_field(-7, 7), rate=_field(-5, 5))
def test_enu_limits_accept_exactly_what_the_old_ned_check_accepted(pos, vel, acc, yaw, rate):
    old = _old_ned_check(PRM, pos, vel, acc, yaw, rate)
    yaw_enu = yaw if not math.isfinite(yaw) else frames.yaw_ned_to_enu(yaw)
    sp = Setpoint(frames.ned_to_enu(pos), frames.ned_to_enu(vel), frames.ned_to_enu(acc), yaw_enu,
                  frames.yaw_rate_ned_to_enu(rate))
    new = LIMITS.setpoint(sp)
    assert (old == "") == (new == ""), (old, new)
    assert old in new, (old, new)  # the same limit, by its PX4 name


@pytest.mark.parametrize("target, why", [
    ((0.0, 0.0, 3.0), ""),
    ((NAN, 0.0, 3.0), "not finite"),
    ((0.0, math.inf, 3.0), "not finite"),
    ((400.0, 400.0, 3.0), "GF_MAX_HOR_DIST"),
    ((0.0, 0.0, 121.0), "GF_MAX_VER_DIST"),
    ((0.0, 0.0, -0.5), "below the ground"),
])
def test_targets_are_checked_against_the_geofence_in_enu(target, why):
    got = LIMITS.target(target)
    assert (got == "") == (why == "") and why in got


def test_speed_requests_are_in_the_open_interval_up_to_mpc_xy_vel_max():
    assert LIMITS.speed(PRM.xy_vel_max_m_s) == "" and LIMITS.speed(0.1) == ""
    for bad in (0.0, -1.0, PRM.xy_vel_max_m_s + 0.01, NAN, math.inf):
        assert "MPC_XY_VEL_MAX" in LIMITS.speed(bad)


# ====================================================================== offboard converter
HERE = (3.0, -2.0, 4.0)        # the vehicle (ENU)
HEADING_ENU = math.radians(30)  # the vehicle's yaw (ENU, from east counter-clockwise)
REF = SegmentReference((3.5, -2.0, 4.2), (0.2, 0.0, 0.0), (0.0, 0.1, 0.0), 0.4, 0.0, 0)
T_US = 500_000
POS, VEL, ACC = (1.0, 2.0, -3.0), (0.3, -0.4, 0.5), (0.6, 0.7, -0.8)  # as sent (the message's frame)
YAW_NED, RATE_NED = 0.25, -0.3
LOCAL = [mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_OFFSET_NED, mav.MAV_FRAME_BODY_NED,
         mav.MAV_FRAME_BODY_OFFSET_NED]


def _body_to_enu(v):
    """Heading frame (forward, right, down) -> ENU, from the geometry: forward is the heading."""
    c, s = math.cos(HEADING_ENU), math.sin(HEADING_ENU)
    f, r, d = v
    return (f * c + r * s, f * s - r * c, -d)


def _expected_fields(frame):
    body = frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED)
    to_enu = _body_to_enu if body else frames.ned_to_enu
    pos = _body_to_enu(POS) if frame == mav.MAV_FRAME_BODY_OFFSET_NED else frames.ned_to_enu(POS)
    if frame in (mav.MAV_FRAME_LOCAL_OFFSET_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
        pos = tuple(HERE[k] + pos[k] for k in range(3))
    return pos, to_enu(VEL), to_enu(ACC)


@pytest.mark.parametrize("frame", LOCAL)
@pytest.mark.parametrize("use_p, use_v, use_a, use_yaw, use_rate", list(itertools.product([0, 1], repeat=5)))
def test_every_local_frame_and_type_mask_group_becomes_the_documented_reference(frame, use_p, use_v, use_a,
                                                                               use_yaw, use_rate):
    mask = ((0 if use_p else 0b111) | (0 if use_v else 0b111_000) | (0 if use_a else 0b111_000_000)
            | (0 if use_yaw else 1024) | (0 if use_rate else 2048))
    msg = SimpleNamespace(coordinate_frame=frame, type_mask=mask, x=POS[0], y=POS[1], z=POS[2], vx=VEL[0],
                          vy=VEL[1], vz=VEL[2], afx=ACC[0], afy=ACC[1], afz=ACC[2], yaw=YAW_NED, yaw_rate=RATE_NED)
    snap = SimpleNamespace(position_enu_m=HERE, euler_rad=(0.0, 0.0, HEADING_ENU))
    sp = setpoints.setpoint_from_local(msg, snap)
    ref = reference_from_setpoint(T_US, sp, REF, HERE, PRM.offboard_loss_timeout_s)
    pos, vel, acc = _expected_fields(frame)
    ref_p, ref_v, ref_yaw = REF.at(T_US)
    for k in range(3):
        if use_p:
            want_p = pos[k]
        elif use_v:  # integrated velocity from the reference (within VELOCITY_REBASE_M of the vehicle here)
            assert abs(ref_p[k] - HERE[k]) <= VELOCITY_REBASE_M
            want_p = ref_p[k]
        else:
            want_p = ref_p[k]
        want_v = vel[k] if use_v else (ref_v[k] if use_a and not use_p else 0.0)
        assert ref.position_enu_m[k] == pytest.approx(want_p, abs=1e-12), k
        assert ref.velocity_enu_m_s[k] == pytest.approx(want_v, abs=1e-12), k
        assert ref.acceleration_enu_m_s2[k] == pytest.approx(acc[k] if use_a else 0.0, abs=1e-12), k
    assert ref.yaw_rad == pytest.approx(frames.yaw_ned_to_enu(YAW_NED) if use_yaw else ref_yaw)
    assert ref.yaw_rate_rad_s == pytest.approx(-RATE_NED if use_rate else 0.0)
    assert ref.t0_us == T_US


def test_a_velocity_axis_rebases_on_the_vehicle_when_its_reference_ran_ahead():
    far = SegmentReference((HERE[0] + VELOCITY_REBASE_M + 0.5, HERE[1], HERE[2]))
    ref = reference_from_setpoint(T_US, Setpoint(NAN3, (1.0, 0.0, 0.0)), far, HERE, 1.0)
    assert ref.position_enu_m == (HERE[0], HERE[1], HERE[2]) and ref.velocity_enu_m_s == (1.0, 0.0, 0.0)


def test_a_global_setpoint_is_enu_with_its_position_bits_on_north_east_down():
    import pymap3d
    from tiltrotor_sitl.core.geodesy import Home, LocalGeodetic
    geo = LocalGeodetic(Home(47.0, 8.0, 400.0))
    lat, lon, _ = pymap3d.enu2geodetic(10.0, 20.0, 5.0, 47.0, 8.0, 400.0)
    msg = SimpleNamespace(coordinate_frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, type_mask=0b110111_111_001,
                          lat_int=round(lat * 1e7), lon_int=round(lon * 1e7), alt=5.0, vx=0, vy=0, vz=0,
                          afx=0, afy=0, afz=0, yaw=0, yaw_rate=0)
    sp = setpoints.setpoint_from_global(msg, geo, 400.0)  # x (north) ignored: ENU y is unused
    assert math.isnan(sp.position_enu_m[1])
    assert sp.position_enu_m[0] == pytest.approx(10.0, abs=0.02) and sp.position_enu_m[2] == pytest.approx(5.0, abs=0.02)


# ====================================================================== the sequencer
def _kinds(steps):
    return [type(s).__name__ for s in steps]


def test_a_mission_that_starts_on_the_ground_takes_off_first_then_flies_stop_and_go():
    m = Mission([MissionItem(0, NAV_WAYPOINT, (10.0, 0.0, 3.0), param1=2.0),
                 MissionItem(1, NAV_WAYPOINT, (10.0, 10.0, 3.0)), MissionItem(2, NAV_LAND, (10.0, 10.0, NAN))])
    steps = m.begin(True, (0.0, 0.0, 0.0), 2.5)
    assert _kinds(steps) == ["Say", "TakeOff"] and steps[1] == seq.TakeOff(3.0, implicit=True)
    assert m.state is MissionState.TAKEOFF_IMPLICIT and m.tick(0, False, False, (0, 0, 3.0), 2.5) == []
    assert m.tick(1, True, False, (0.0, 0.0, 3.0), 2.5) == [seq.FlyTo((10.0, 0.0, 3.0), None)]
    steps = m.tick(2, True, False, (10.0, 0.0, 3.0), 2.5)
    assert steps == [seq.Reached(0)] and m.state is MissionState.WAIT and m.wait_until_us == 2 + 2_000_000
    assert m.tick(2_000_001, False, False, (10.0, 0.0, 3.0), 2.5) == []
    assert m.tick(2_000_002, False, False, (10.0, 0.0, 3.0), 2.5) == [seq.FlyTo((10.0, 10.0, 3.0), None)]
    assert m.current == 1 and m.mavlink_state(True) == 3 and m.mavlink_state(False) == 4
    steps = m.tick(3_000_000, True, False, (10.0, 10.0, 3.0), 2.5)
    assert steps == [seq.Reached(1), seq.FlyTo((10.0, 10.0, 3.0))] and m.state is MissionState.LAND_APPROACH
    assert m.tick(3_000_001, True, False, (10.0, 10.0, 3.0), 2.5) == [seq.Land()]
    steps = m.reached(4_000_000, True, (10.0, 10.0, 0.0), 2.5)  # touchdown
    assert steps == [seq.Reached(2), seq.Say(6, "Mission finished")] and m.state is MissionState.DONE
    assert m.mavlink_state(False) == 5 and not m.active


def test_items_done_at_once_are_passed_in_a_bounded_loop_and_the_speed_changes_in_order():
    n = 600
    items = [MissionItem(i, DO_CHANGE_SPEED, NAN3, 1.0, 1.0 + i % 7) for i in range(n)]
    m = Mission(items + [MissionItem(n, NAV_TAKEOFF, (NAN, NAN, 3.0))])
    steps = m.begin(False, (0.0, 0.0, 1.0), 2.5)  # airborne: no implicit takeoff
    speeds = [s.speed_m_s for s in steps if isinstance(s, seq.ChangeSpeed)]
    assert speeds == [1.0 + i % 7 for i in range(n)]
    assert [s.seq for s in steps if isinstance(s, seq.Reached)] == list(range(n))
    assert steps[-1] == seq.TakeOff(3.0) and m.state is MissionState.TAKEOFF and m.current == n


def test_the_last_item_reached_in_the_air_holds_and_loiter_unlimited_waits_for_ever():
    m = Mission([MissionItem(0, NAV_WAYPOINT, (1.0, 0.0, 3.0))])
    m.begin(False, (0.0, 0.0, 3.0), 2.5)
    assert m.tick(10, True, False, (1.0, 0.0, 3.0), 2.5) == [seq.Reached(0), seq.Say(6, "Mission finished, holding"),
                                                             seq.Hold()]
    u = Mission([MissionItem(0, NAV_LOITER_UNLIM, (1.0, 0.0, 3.0)), MissionItem(1, NAV_WAYPOINT, (2.0, 0, 3.0))])
    u.begin(False, (0.0, 0.0, 3.0), 2.5)
    assert u.tick(10, True, False, (1.0, 0.0, 3.0), 2.5) == [seq.Reached(0)] and u.state is MissionState.WAIT
    assert u.tick(10 ** 15, False, False, (1.0, 0.0, 3.0), 2.5) == []


def test_set_current_and_the_acceptance_radius():
    m = Mission([MissionItem(0, NAV_WAYPOINT, (1.0, 0.0, 3.0), param2=0.5), MissionItem(1, NAV_LAND, NAN3)])
    assert m.acceptance_radius_m(2.0) == 0.5
    assert m.set_current(1).ok and m.current == 1 and m.acceptance_radius_m(2.0) == 2.0
    assert not m.set_current(2).ok and m.current == 1
    assert Mission().mavlink_state(False) == 1 and Mission([MissionItem(0, NAV_LAND, NAN3)]).mavlink_state(False) == 2


# ====================================================================== the land detector
def test_the_land_detector_reports_a_touchdown_and_the_auto_disarm_due():
    from tiltrotor_sitl.flight.land_detector import LandDetector
    prm = FlightParams(disarm_after_land_s=2.0, disarm_preflight_s=10.0)
    ld = LandDetector()
    ld.armed(0)
    assert ld.disarm_deadline_us(prm) == 10_000_000 and "COM_DISARM_PRFLT = 10 s" in ld.disarm_due(10_000_000, prm)
    assert not ld.update(1_000_000, False, True) and ld.airborne and ld.disarm_deadline_us(prm) is None
    assert ld.update(5_000_000, True, True)  # touchdown
    assert not ld.update(5_001_000, True, True)  # still down: not a second touchdown
    assert ld.disarm_due(6_999_999, prm) == "" and ld.disarm_due(7_000_000, prm) == "auto disarm: landed"
    assert _disarm_is_off(ld)


def _disarm_is_off(ld) -> bool:
    """COM_DISARM_LAND = 0 never disarms."""
    off = FlightParams(disarm_after_land_s=0.0)
    return ld.disarm_deadline_us(off) is None and ld.disarm_due(10 ** 12, off) == ""
