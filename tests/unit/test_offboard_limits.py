"""Issue 9 item 1: position-only setpoints are flown within PX4's MPC_* limits (profiles.py, the one
limiter the auto modes and OFFBOARD share), and a hard touchdown is a crash, not a landing."""

from __future__ import annotations

import math
from types import SimpleNamespace

from hypothesis import given, settings, strategies as st

from support.flight_driver import Driver
from tiltrotor_sitl.flight.land_detector import tilt_rad
from tiltrotor_sitl.flight.params import FlightParams
from tiltrotor_sitl.core.events import SegmentReference
from tiltrotor_sitl.flight.profiles import JERK_PIECE_US, LAND_SLOW_ALT_M, line_profile, offboard_plan, velocity_ramp_plan
from tiltrotor_sitl.flight.types import ACCEPTED, CRITICAL, INFO, Setpoint

NAN3 = (math.nan, math.nan, math.nan)
EPS = 1e-6


def _samples(pieces, t_end_us, n=400):
    """(t_us, p, v, a) along a profile: each instant evaluated on the piece that has started."""
    t0 = pieces[0].t_us
    span = max(1, t_end_us - t0)
    out = []
    for i in range(n + 1):
        t = t0 + span * i // n
        piece = [q for q in pieces if q.t_us <= t][-1]
        p, v = piece.at(t)
        out.append((t, p, v, piece.a))
    return out


def _assert_within(pieces, t_end, rising, v_hor, v_up, v_down, a_hor, a_up, a_down) -> None:
    """Every sampled instant of a line within its speed and acceleration limits."""
    for _, _, v, a in _samples(pieces, t_end):
        assert math.hypot(v[0], v[1]) <= v_hor * (1 + 1e-6) + EPS
        assert v[2] <= v_up * (1 + 1e-6) + EPS and -v[2] <= v_down * (1 + 1e-6) + EPS
        assert math.hypot(a[0], a[1]) <= a_hor * (1 + 1e-6) + EPS
        assert abs(a[2]) <= (a_up if rising else a_down) * (1 + 1e-6) + EPS


coord = st.floats(-60.0, 60.0, allow_nan=False)
alt = st.floats(0.0, 60.0, allow_nan=False)
lim = st.floats(0.3, 15.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(p0=st.tuples(coord, coord, alt), p1=st.tuples(coord, coord, alt), v_hor=lim, v_up=lim, v_down=lim,
       a_hor=lim, a_up=lim, a_down=lim)
def test_a_step_target_is_flown_within_every_speed_and_acceleration_limit_and_reaches_it(
        p0, p1, v_hor, v_up, v_down, a_hor, a_up, a_down):
    pieces, t_end = line_profile(0, p0, p1, v_hor, v_up, v_down, a_hor, a_up, a_down)
    _assert_within(pieces, t_end, p1[2] > p0[2], v_hor, v_up, v_down, a_hor, a_up, a_down)
    last = pieces[-1]
    assert last.t_us == t_end and last.v == (0.0, 0.0, 0.0) and last.a == (0.0, 0.0, 0.0)
    assert all(abs(last.p[k] - p1[k]) < 1e-9 for k in range(3))
    # continuity: the piece before the rest piece ends where the target is (no hidden step)
    if len(pieces) > 1:
        p, v = pieces[-2].at(t_end)
        assert math.dist(p, p1) < 1e-3 and math.hypot(*v) < 1e-3


@settings(max_examples=100, deadline=None)
@given(here=st.tuples(coord, coord, st.floats(0.5, 40.0)), vel=st.tuples(*[st.floats(-8.0, 8.0)] * 3),
       target=st.tuples(coord, coord, alt))
def test_an_offboard_plan_from_a_moving_vehicle_brakes_then_flies_within_the_setpoint_limits(here, vel, target):
    prm = FlightParams()
    snap = SimpleNamespace(position_enu_m=here, velocity_enu_m_s=vel, euler_rad=(0.0, 0.0, 0.0))
    plan = offboard_plan(1_000_000, snap, None, target, 0.0, prm)
    speed0 = math.hypot(*vel)
    braking = len(plan.pieces) > 1 and plan.pieces[0].v == tuple(vel) and speed0 > 0.0
    for t, p, v, a in _samples(plan.pieces, plan.t_end_us):
        if braking and t < plan.pieces[1].t_us:  # the brake starts at the vehicle's velocity and only slows it
            assert math.hypot(*v) <= speed0 + EPS
            continue
        assert math.hypot(v[0], v[1]) <= prm.xy_vel_max_m_s + EPS
        assert v[2] <= prm.z_vel_max_up_m_s + EPS and -v[2] <= prm.z_vel_max_down_m_s + EPS
        assert math.hypot(a[0], a[1]) <= prm.acc_hor_m_s2 + EPS
        assert abs(a[2]) <= max(prm.acc_up_m_s2, prm.acc_down_m_s2) + EPS
    if target[2] > 0.3:
        assert plan.pieces[-1].p == tuple(float(c) for c in target) and plan.pieces[-1].v == (0.0, 0.0, 0.0)
    else:  # a target on the ground: the last metre at MPC_LAND_SPEED
        last = plan.pieces[-1]
        assert last.v == (0.0, 0.0, -prm.land_speed_m_s) and last.p[2] <= LAND_SLOW_ALT_M + EPS


def _fly_steps(d, steps):
    """OFFBOARD from the ground, position-only setpoints re-sent at 20 Hz (as MAVSDK does);
    returns the largest horizontal, climb and descent speeds and the last descent before contact."""
    peak = {"hor": 0.0, "up": 0.0, "down": 0.0, "touch": 0.0, "ref_hor": 0.0, "ref_up": 0.0, "ref_down": 0.0}
    last_air = [0.0]

    def watch(dd):
        v = dd.snap.velocity_enu_m_s
        rv = dd.fl.reference.at(dd.t)[1]
        for pre, w in (("", v), ("ref_", rv)):
            peak[pre + "hor"] = max(peak[pre + "hor"], math.hypot(w[0], w[1]))
            peak[pre + "up"] = max(peak[pre + "up"], w[2])
            peak[pre + "down"] = max(peak[pre + "down"], -w[2])
        if dd.snap.on_ground and last_air[0] > 0.0:
            peak["touch"] = max(peak["touch"], last_air[0])
        last_air[0] = 0.0 if dd.snap.on_ground else -v[2]

    for target, secs in steps:
        sp = Setpoint(target, NAN3, NAN3, yaw_enu_rad=0.0)
        end = d.t + int(secs * 1e6)
        while d.t < end:
            assert d.do(d.fl.offboard_setpoint, sp).result == ACCEPTED
            if d.fl.mode != "OFFBOARD":  # the first setpoint: OFFBOARD, then arm (once)
                assert d.do(d.fl.set_mode, "OFFBOARD").result == ACCEPTED
                assert d.do(d.fl.arm).result == ACCEPTED
            d.run_until(d.t + 50_000, on_step=watch)
    return peak


def test_the_offboard_position_ned_steps_stay_within_mpc_limits_and_touch_down_at_land_speed():
    d = Driver()
    prm = d.fl.params
    # offboard_position_ned.py's steps in ENU: up 5 m, 5 m north, 10 m east, down to the ground
    peak = _fly_steps(d, [((0.0, 0.0, 0.0), 0.5), ((0.0, 0.0, 5.0), 10), ((0.0, 5.0, 5.0), 10),
                          ((10.0, 5.0, 5.0), 15), ((10.0, 0.0, 0.0), 10)])
    print(f"peaks: {peak}")
    # the reference is within the limits exactly; the vehicle follows it with the FL controller's
    # overshoot of an acceleration step (constant-acceleration pieces), within the stated 15 % (README)
    assert peak["ref_up"] <= prm.z_vel_max_up_m_s + EPS and peak["ref_down"] <= prm.z_vel_max_down_m_s + EPS
    assert peak["up"] <= prm.z_vel_max_up_m_s * 1.15
    assert peak["down"] <= prm.z_vel_max_down_m_s * 1.15
    assert peak["hor"] <= prm.xy_vel_max_m_s
    assert abs(peak["touch"] - prm.land_speed_m_s) <= 0.2  # the stated tolerance (README)
    texts = [t for s, t in d.texts]
    assert "Landing detected" in texts and not any(s <= CRITICAL for s, _ in d.texts), d.texts
    assert math.dist(d.snap.position_enu_m, (10.0, 0.0, 0.0)) < 0.3


def test_a_kill_in_the_air_falls_and_the_impact_is_a_crash_not_a_landing():
    d = Driver()
    _fly_steps(d, [((0.0, 0.0, 0.0), 0.5), ((0.0, 0.0, 8.0), 8)])
    assert d.snap.position_enu_m[2] > 7.0
    assert d.do(d.fl.disarm, True, "kill").result == ACCEPTED
    reason = [""]

    def watch(dd):
        reason[0] = reason[0] or dd.fl.take_crash()

    d.run_until(d.t + 5_000_000, on_step=watch)
    assert "impact" in reason[0] and "TR_CRASH_SPEED" in reason[0], reason
    assert (INFO, "Landing detected") not in d.texts


def test_a_gentle_touchdown_is_not_judged_a_crash_and_tilt_on_contact_is():
    prm = FlightParams()
    d = Driver()
    ld = d.fl.land_detector
    ld.observe_air((0.0, 0.0, -0.7), (0.05, -0.05, 1.0))
    assert ld.crash_reason(prm) == ""
    ld.observe_air((0.0, 0.0, -0.7), (0.9, 0.0, 0.0))
    assert "MPC_TILTMAX_AIR" in ld.crash_reason(prm)
    assert abs(tilt_rad((0.3, 0.4, 2.0)) - math.acos(math.cos(0.3) * math.cos(0.4))) < 1e-12


vel = st.floats(-12.0, 12.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(v_from=st.tuples(vel, vel, st.floats(-1.5, 3.0)), v_to=st.tuples(vel, vel, st.floats(-1.5, 3.0)),
       rate=st.floats(-1.0, 1.0))
def test_a_velocity_setpoint_is_reached_within_the_acceleration_limits_without_a_step(v_from, v_to, rate):
    prm = FlightParams()
    ref = SegmentReference((1.0, 2.0, 3.0), v_to, (0.0, 0.0, 0.0), 0.5, rate, 2_000_000)
    plan = velocity_ramp_plan(2_000_000, v_from, ref, prm)
    first = plan.pieces[0]
    assert first.t_us == 2_000_000 and first.p == (1.0, 2.0, 3.0)
    assert math.dist(first.v, v_from) < 1e-9 or math.dist(v_from, v_to) < 1e-6  # continuous in velocity
    for _, _, _, a in _samples(plan.pieces, plan.t_end_us):
        assert math.hypot(a[0], a[1]) <= prm.acc_hor_m_s2 + EPS
        assert (a[2] <= prm.acc_up_m_s2 + EPS) and (-a[2] <= prm.acc_down_m_s2 + EPS)
    last = plan.pieces[-1]
    assert math.dist(last.v, v_to) < 1e-9 and last.t_us == plan.t_end_us
    if len(plan.pieces) == 2:  # the ramp ends at the setpoint's velocity (within one microsecond's worth)
        _, v_end = first.at(last.t_us)
        assert math.dist(v_end, v_to) < 1e-4 * (1 + math.dist(v_from, v_to))
        # yaw turns on at the setpoint's rate through the ramp
        r = plan.reference(last)
        assert abs(r.yaw_rad - (0.5 + rate * (last.t_us - 2_000_000) * 1e-6)) < 1e-9 and r.yaw_rate_rad_s == rate


@settings(max_examples=150, deadline=None)
@given(p0=st.tuples(coord, coord, alt), p1=st.tuples(coord, coord, alt), v_hor=lim, v_up=lim, v_down=lim,
       a_hor=lim, a_up=lim, a_down=lim, jerk=st.floats(0.5, 30.0))
def test_a_line_never_exceeds_the_speed_acceleration_or_jerk_limit(p0, p1, v_hor, v_up, v_down, a_hor, a_up,
                                                                    a_down, jerk):
    """MPC_JERK_AUTO / MPC_JERK_MAX: each piece's acceleration is constant (the kernel's segment is
    quadratic), so the jerk-limited acceleration is sampled every JERK_PIECE_US: at no piece
    boundary does it step by more than J * JERK_PIECE_US (a trapezoid steps by the whole limit)."""
    pieces, t_end = line_profile(0, p0, p1, v_hor, v_up, v_down, a_hor, a_up, a_down, jerk)
    _assert_within(pieces, t_end, p1[2] > p0[2], v_hor, v_up, v_down, a_hor, a_up, a_down)
    step = jerk * JERK_PIECE_US * 1e-6
    for q0, q1 in zip(pieces, pieces[1:]):
        assert math.dist(q0.a, q1.a) <= step * (1 + 1e-6) + EPS, (q0, q1)
    assert pieces[-1].t_us == t_end and math.dist(pieces[-1].p, p1) < 1e-9
    if len(pieces) > 1:  # the last moving piece ends at rest on the target (no hidden step)
        p, v = pieces[-2].at(t_end)
        assert math.dist(p, p1) < 1e-3 and math.hypot(*v) < 1e-3 and math.hypot(*pieces[-2].a) <= step + EPS
