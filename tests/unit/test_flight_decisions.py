"""The flight logic's decisions as pure functions (flight/failsafe.py, flight/arming.py): what
each returns for the state it is given, beside the FlightLogic tests that fly them."""

from __future__ import annotations

import math

from hypothesis import given, strategies as st

from tiltrotor_sitl.flight.arming import prearm_failures
from tiltrotor_sitl.flight.failsafe import FailsafeAction, decide_failsafe, det_warned, offboard_signal
from tiltrotor_sitl.flight.params import FlightParams
from tiltrotor_sitl.flight.types import FlightMode

M = FlightMode
PRM = FlightParams()  # COM_OF_LOSS_T 1 s
LOSS_US = int(PRM.offboard_loss_timeout_s * 1e6)


def test_offboard_setpoint_loss_holds_at_com_of_loss_t_and_only_in_offboard():
    t = 50_000_000
    assert decide_failsafe(t, M.OFFBOARD, t - LOSS_US + 1, None, PRM) is FailsafeAction.NONE
    assert decide_failsafe(t, M.OFFBOARD, t - LOSS_US, None, PRM) is FailsafeAction.HOLD
    assert decide_failsafe(t, M.OFFBOARD, None, None, PRM) is FailsafeAction.HOLD
    for mode in (M.AUTO_LOITER, M.AUTO_MISSION, M.POSCTL):  # (POSCTL with live manual control)
        assert decide_failsafe(t, mode, None, None, PRM, last_manual_us=t) is FailsafeAction.NONE


def test_manual_control_loss_holds_at_com_rc_loss_t_only_in_the_stick_modes_then_nav_rcl_act():
    t, rc_us = 50_000_000, int(PRM.rc_loss_timeout_s * 1e6)
    for mode in (M.POSCTL, M.ALTCTL):
        assert decide_failsafe(t, mode, None, None, PRM, last_manual_us=t - rc_us) is FailsafeAction.NONE
        assert decide_failsafe(t, mode, None, None, PRM, last_manual_us=t - rc_us - 1) is FailsafeAction.RC_HOLD
    for mode in (M.AUTO_LOITER, M.AUTO_MISSION, M.ORBIT):
        assert decide_failsafe(t, mode, None, None, PRM, last_manual_us=None) is FailsafeAction.NONE
    for act, want in ((1, FailsafeAction.STAY), (2, FailsafeAction.RETURN), (3, FailsafeAction.LAND)):
        prm = FlightParams(rc_loss_action=act)
        assert decide_failsafe(t, M.AUTO_LOITER, None, t, prm, None, "manual control loss: hold") is want


def test_the_failsafe_hold_lands_when_its_com_fail_act_t_is_due():
    t = 50_000_000
    assert decide_failsafe(t, M.AUTO_LOITER, None, t + 1, PRM) is FailsafeAction.NONE
    assert decide_failsafe(t, M.AUTO_LOITER, None, t, PRM) is FailsafeAction.LAND


@given(st.integers(0, 10**10), st.one_of(st.none(), st.integers(0, 10**10)))
def test_a_live_stream_and_a_lost_one_meet_only_at_com_of_loss_t(t_us, last_us):
    lost = decide_failsafe(t_us, M.OFFBOARD, last_us, None, PRM) is FailsafeAction.HOLD
    live = offboard_signal(t_us, last_us, PRM)
    assert lost or live
    assert not (lost and live) or t_us - last_us == LOSS_US


def test_the_det_margin_warning_sets_below_tr_det_warn_and_rearms_above_twice_it():
    thr = PRM.det_warn_ratio
    assert det_warned(True, thr * 0.9, False, PRM) is True
    assert det_warned(True, thr * 1.5, True, PRM) is True  # hysteresis: still warned
    assert det_warned(True, thr * 2.1, True, PRM) is False
    assert det_warned(False, thr * 0.1, False, PRM) is False  # on the ground: no warning
    assert det_warned(True, math.nan, True, PRM) is True


def test_prearm_failures_give_one_reason_per_failed_check():
    ok = dict(saturates=False, gait_name="gait1", mission_loaded=True, offboard_signal=True)
    assert prearm_failures(M.AUTO_LOITER, **ok) == []
    assert prearm_failures(M.AUTO_LAND, **ok) == [f"{M.AUTO_LAND} is not an armable mode"]
    assert prearm_failures(M.AUTO_MISSION, **{**ok, "mission_loaded": False}) == ["no mission loaded"]
    assert prearm_failures(M.OFFBOARD, **{**ok, "offboard_signal": False}) == ["no offboard setpoint stream"]
    assert prearm_failures(M.OFFBOARD, **{**ok, "offboard_signal": None}) == []  # not checked without a time
    both = prearm_failures(M.AUTO_MISSION, **{**ok, "saturates": True, "mission_loaded": False})
    assert len(both) == 2 and both[0].startswith("gait gait1 cannot hover")
