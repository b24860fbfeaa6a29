"""Orbit (MAV_CMD_DO_ORBIT, flight/orbit.py) and manual control (MANUAL_CONTROL sticks, RC loss,
flight/manual.py) in the pure flight logic against the real core, in simulation time."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from support.flight_driver import Driver
from tiltrotor_sitl.flight.manual import Sticks, expo_deadzone
from tiltrotor_sitl.flight.orbit import Orbit, OrbitYaw, circle_pieces, tangential_acceleration
from tiltrotor_sitl.flight.params import FlightParams
from tiltrotor_sitl.flight.types import ACCEPTED, DENIED

NAN = math.nan
CENTRE = (NAN, NAN)


def _fly_to(d: Driver, alt=5.0):
    assert d.do(d.fl.arm).result == ACCEPTED
    assert d.do(d.fl.takeoff, alt).result == ACCEPTED
    d.run_until(d.t + 8_000_000)
    assert d.fl.mode == "AUTO.LOITER" and not d.snap.on_ground


@settings(max_examples=60, deadline=None)
@given(r=st.floats(1.0, 300.0), frac=st.floats(0.05, 0.95), cw=st.booleans(), a0=st.floats(-math.pi, math.pi))
def test_the_circle_reference_stays_on_the_circle_within_the_speed_and_acceleration_limits(r, frac, cw, a0):
    prm = FlightParams()
    v = frac * min(prm.xy_vel_max_m_s, math.sqrt(prm.acc_hor_m_s2 * r))  # what orbit() accepts
    orbit = Orbit((3.0, -4.0), 10.0, r if cw else -r, v, OrbitYaw.FRONT_TO_CENTER, 0.0, approaching=False)
    a_t = tangential_acceleration(orbit, prm.acc_hor_m_s2, prm.acc_max_m_s2)
    pieces, t_end, _ = circle_pieces(0, orbit, a0, 0.0, a_t, horizon_us=20_000_000)
    assert t_end > 0 and pieces
    for p in pieces:
        assert math.hypot(p.p[0] - 3.0, p.p[1] + 4.0) == pytest.approx(r, rel=1e-9)
        assert math.hypot(*p.v) <= v + 1e-9
        assert math.hypot(*p.a) <= prm.acc_max_m_s2 + 1e-9
        # the direction: PX4's positive radius is clockwise seen from above (ENU angle falling)
        cross = (p.p[0] - 3.0) * p.v[1] - (p.p[1] + 4.0) * p.v[0]
        assert cross <= 1e-9 if cw else cross >= -1e-9
        # facing the centre
        assert math.cos(p.yaw_rad - math.atan2(-4.0 - p.p[1], 3.0 - p.p[0])) == pytest.approx(1.0, abs=1e-9)


def test_orbit_flies_the_commanded_circle_and_reports_it():
    d = Driver()
    _fly_to(d)
    assert d.do(d.fl.set_mode, "ORBIT").result == DENIED  # entered with DO_ORBIT only
    assert d.do(d.fl.orbit, 6.0, 2.0, 0.0, (10.0, 0.0), 5.0).result == ACCEPTED
    assert d.fl.mode == "ORBIT" and d.fl.orbit_status.radius_m == 6.0
    d.run_until(d.t + 15_000_000)  # the approach (4 m) and the ramp
    radii, t0 = [], d.t
    d.run_until(t0 + 20_000_000, on_step=lambda dd: radii.append(math.hypot(dd.snap.position_enu_m[0] - 10.0,
                                                                           dd.snap.position_enu_m[1])))
    assert max(abs(r - 6.0) for r in radii) < 0.3, (min(radii), max(radii))
    assert abs(d.snap.position_enu_m[2] - 5.0) < 0.2
    assert d.do(d.fl.orbit, 10.0, 6.0, NAN, CENTRE, NAN).result == DENIED  # v^2 = 36 >= MPC_ACC_HOR * r = 30


def test_orbit_is_refused_on_the_ground():
    d = Driver()
    d.do(d.fl.arm)
    assert d.do(d.fl.orbit, 5.0, 1.0, 0.0, CENTRE, NAN).result == DENIED


def test_expo_deadzone_is_px4s_curve():
    assert expo_deadzone(0.05, 0.6) == 0.0 and expo_deadzone(1.0, 0.6) == pytest.approx(1.0)
    assert expo_deadzone(-1.0, 0.6) == pytest.approx(-1.0) and 0 < expo_deadzone(0.5, 0.6) < 0.5


def test_posctl_needs_manual_control_and_sticks_fly_velocity():
    prm = FlightParams()
    d = Driver(params=prm)
    assert d.do(d.fl.set_mode, "POSCTL").result == DENIED  # no manual control yet
    _fly_to(d, 5.0)
    d.do(d.fl.manual_input, Sticks(0.0, 0.0, 0.0, 0.0))
    assert d.do(d.fl.set_mode, "POSCTL").result == ACCEPTED
    yaw = d.snap.euler_rad[2]
    for _ in range(60):  # full forward stick for 6 s, at 10 Hz
        d.do(d.fl.manual_input, Sticks(1.0, 0.0, 0.0, 0.0))
        d.run_until(d.t + 100_000)
    v = d.snap.velocity_enu_m_s
    assert math.hypot(v[0], v[1]) == pytest.approx(prm.vel_manual_m_s, rel=0.05)
    assert math.cos(math.atan2(v[1], v[0]) - yaw) > 0.99  # forward is the heading
    for _ in range(60):  # centred: brake and hold
        d.do(d.fl.manual_input, Sticks(0.0, 0.0, 0.0, 0.0))
        d.run_until(d.t + 100_000)
    assert math.hypot(*d.snap.velocity_enu_m_s) < 0.1 and d.fl.mode == "POSCTL"


@pytest.mark.parametrize("action, mode", [(1, "AUTO.LOITER"), (2, "AUTO.RTL"), (3, "AUTO.LAND")])
def test_manual_control_loss_holds_after_com_rc_loss_t_then_nav_rcl_act(action, mode):
    prm = FlightParams(rc_loss_timeout_s=0.5, failsafe_action_delay_s=2.0, rc_loss_action=action)
    d = Driver(params=prm)
    _fly_to(d, 5.0)
    d.do(d.fl.manual_input, Sticks(0.0, 0.0, 0.0, 0.0))
    d.do(d.fl.set_mode, "ALTCTL")
    last = d.t
    d.run_until(last + 490_000)
    assert d.fl.mode == "ALTCTL" and not d.fl.failsafe
    d.run_until(last + 520_000)
    assert d.fl.mode == "AUTO.LOITER" and d.fl.failsafe.startswith("manual")
    d.run_until(last + 2_520_000)
    assert d.fl.mode == mode
    assert any("COM_RC_LOSS_T" in t for _, t in d.texts)


def test_manual_control_back_during_the_hold_returns_to_the_stick_mode():
    d = Driver(params=FlightParams(failsafe_action_delay_s=3.0))
    _fly_to(d, 5.0)
    d.do(d.fl.manual_input, Sticks(0.0, 0.0, 0.0, 0.0))
    d.do(d.fl.set_mode, "POSCTL")
    d.run_until(d.t + 1_000_000)
    assert d.fl.mode == "AUTO.LOITER"
    d.do(d.fl.manual_input, Sticks(0.0, 0.0, 0.0, 0.0))
    assert d.fl.mode == "POSCTL" and not d.fl.failsafe


def test_other_modes_ignore_manual_control_loss():
    d = Driver()
    _fly_to(d, 5.0)
    d.do(d.fl.manual_input, Sticks(0.0, 0.0, 0.0, 0.0))
    d.run_until(d.t + 3_000_000)
    assert d.fl.mode == "AUTO.LOITER" and not d.fl.failsafe


def test_arming_in_posctl_needs_manual_control_and_a_climb_stick_lifts_off():
    d = Driver()
    d.do(d.fl.manual_input, Sticks(0.0, 0.0, 0.0, 0.0))
    assert d.do(d.fl.set_mode, "POSCTL").result == ACCEPTED
    d.run_until(d.t + 1_000_000)  # the input is now older than COM_RC_LOSS_T
    res = d.do(d.fl.arm)
    assert res.result == DENIED and "no manual control input" in res.text
    d.do(d.fl.manual_input, Sticks(0.0, 0.0, 0.0, 0.0))
    assert d.do(d.fl.arm).result == ACCEPTED
    for _ in range(30):  # centred throttle on the ground: it stays down
        d.do(d.fl.manual_input, Sticks(0.0, 0.0, 0.0, 0.0))
        d.run_until(d.t + 100_000)
    assert d.snap.on_ground
    for _ in range(30):  # full climb stick for 3 s: MPC_Z_VEL_MAX_UP
        d.do(d.fl.manual_input, Sticks(0.0, 0.0, 1.0, 0.0))
        d.run_until(d.t + 100_000)
    assert not d.snap.on_ground and d.snap.position_enu_m[2] > 3.0 and d.fl.mode == "POSCTL"
