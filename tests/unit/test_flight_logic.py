"""The pure flight logic driven against the real core (no sockets): modes, PX4's offboard rules
in simulation time, pre-arm checks, setpoint limits, and setpoint -> control at the next step."""

from __future__ import annotations

import math

import pytest

from tiltrotor_sitl.flight.params import FlightParams
from tiltrotor_sitl.flight.types import (ACCEPTED, DENIED, NAV_LAND, NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF, NAV_WAYPOINT,
                                        MissionItem, Setpoint)
from support.flight_driver import Driver

NAN3 = (math.nan,) * 3


def _fly_to(d: Driver, alt=3.0):
    assert d.do(d.fl.arm).result == ACCEPTED
    assert d.do(d.fl.takeoff, alt).result == ACCEPTED
    d.run_until(d.t + 8_000_000)
    assert d.fl.mode == "AUTO.LOITER" and not d.snap.on_ground
    assert d.snap.position_enu_m[2] == pytest.approx(alt, abs=0.02)


def _hover_in_offboard(d: Driver) -> tuple[float, float, float]:
    """Fly to 3 m, then hold that point in OFFBOARD (one hover setpoint, then the mode); the point."""
    _fly_to(d, 3.0)
    x, y, z = d.snap.position_enu_m
    d.do(d.fl.offboard_setpoint, Setpoint((x, y, z), NAN3, NAN3))
    d.do(d.fl.set_mode, "OFFBOARD")
    return x, y, z


def test_armed_on_the_ground_idles_without_saturation_and_stays_down():
    d = Driver()
    assert d.do(d.fl.arm).result == ACCEPTED
    d.run_until(5_000_000)
    assert d.snap.on_ground and d.snap.armed and d.snap.saturated_steps == 0
    assert min(abs(w) for w in d.snap.rotor_speed_rad_s) >= 100.0  # above the non-zero saturation's floor
    assert d.fl.landed_state == "ON_GROUND"


def test_takeoff_holds_then_land_and_auto_disarm():
    d = Driver()
    _fly_to(d, 3.0)
    assert d.do(d.fl.land).result == ACCEPTED
    d.run_until(d.t + 15_000_000)
    assert d.snap.on_ground and not d.fl.armed  # COM_DISARM_LAND
    assert d.fl.mode == "AUTO.LOITER"  # armable again
    assert any("Landing detected" in t for _, t in d.texts)


def test_preflight_disarm_after_com_disarm_prflt():
    d = Driver(params=FlightParams(disarm_preflight_s=2.0))
    d.do(d.fl.arm)
    d.run_until(1_900_000)
    assert d.fl.armed
    d.run_until(2_100_000)
    assert not d.fl.armed


def test_prearm_checks_are_honest():
    red = Driver("gait2")
    res = red.do(red.fl.arm)
    assert res.result == DENIED and "cannot hover" in res.text
    assert red.do(red.fl.arm, True).result == ACCEPTED  # forced
    d = Driver()
    assert d.do(d.fl.set_mode, "OFFBOARD").result == DENIED  # no setpoint stream
    assert d.do(d.fl.set_mode, "AUTO.MISSION").result == DENIED  # no mission
    d.do(d.fl.set_mode, "AUTO.LAND")
    assert "not an armable mode" in d.do(d.fl.arm).text
    d.do(d.fl.set_mode, "AUTO.LOITER")
    _fly_to(d)
    res = d.do(d.fl.disarm)
    assert res.result == DENIED and "not landed" in res.text


def test_offboard_loss_holds_at_com_of_loss_t_and_lands_com_fail_act_t_later_in_sim_time():
    prm = FlightParams(offboard_loss_timeout_s=0.7, failsafe_action_delay_s=2.5)
    d = Driver(params=prm)
    _fly_to(d)
    x, y, z = d.snap.position_enu_m
    sp = Setpoint((x, y, z), NAN3, NAN3)
    last = [None]

    def stream(dd):
        if dd.t < t_stop and dd.t % 50_000 == 0:
            assert dd.do(dd.fl.offboard_setpoint, sp).result == ACCEPTED
            last[0] = dd.t

    t_stop = d.t + 2_000_000
    d.do(d.fl.offboard_setpoint, sp)
    assert d.do(d.fl.set_mode, "OFFBOARD").result == ACCEPTED
    d.run_until(d.t + 10_000_000, step_us=50_000 - (d.t % 50_000) or 50_000, on_step=stream)
    changes = [(t, m) for t, m in d.modes if t > t_stop - 3_000_000]
    hold = next(t for t, m in changes if m == "AUTO.LOITER")
    land = next(t for t, m in changes if m == "AUTO.LAND")
    assert hold - last[0] == 700_000  # exactly COM_OF_LOSS_T after the last setpoint
    assert land - hold == 2_500_000  # exactly COM_FAIL_ACT_T later
    assert d.fl.failsafe.startswith("offboard")


def test_setpoint_is_applied_at_the_next_control_step():
    d = Driver()
    x, y, z = _hover_in_offboard(d)
    d.run_until(d.t + 100_000)
    t0 = d.t
    res = d.do(d.fl.offboard_setpoint, Setpoint((x, y + 1.0, z), (0.0, 0.5, 0.0), NAN3))  # 1 m north, 0.5 m/s (setpoints are ENU)
    assert res.result == ACCEPTED
    snap = d.sim.advance(1, d.events)  # one physics step
    d.events = []
    # the step that ran at t0 used the new reference: north = ENU y
    assert snap.reference_position_enu_m[1] == pytest.approx(y + 1.0, abs=1e-9)
    assert snap.reference_velocity_enu_m_s[1] == pytest.approx(0.5)
    assert snap.t_us == t0 + 1000


def test_a_setpoint_stamped_with_the_vehicle_clock_extrapolates_from_its_stamp():
    """A script that computed its setpoint for vehicle time T (and stamped it T) but whose message
    arrived 300 ms later is flown as if it had arrived on time; a foreign stamp is not trusted."""
    d = Driver()
    x, y, z = _hover_in_offboard(d)
    d.run_until(d.t + 500_000)
    late_ms = 300
    stamp = d.t // 1000 - late_ms
    d.do(d.fl.offboard_setpoint, Setpoint((x, y + 1.0, z), (0.0, 0.5, 0.0), NAN3, sent_time_boot_ms=stamp))
    snap = d.sim.advance(1, d.events)
    d.events = []
    # the reference at the step that ran at arrival: 1 m north + 0.5 m/s * 0.3 s
    assert snap.reference_position_enu_m[1] == pytest.approx(y + 1.0 + 0.5 * late_ms / 1000, abs=1e-9)
    for foreign in (0, stamp + 5_000, stamp - 10_000):  # not the vehicle's recent past: arrival counts
        t_arrival = d.t
        d.do(d.fl.offboard_setpoint, Setpoint((x, y + 1.0, z), (0.0, 0.5, 0.0), NAN3, sent_time_boot_ms=foreign))
        snap = d.sim.advance(1, d.events)
        d.events = []
        assert snap.reference_position_enu_m[1] == pytest.approx(y + 1.0, abs=1e-9), foreign
        assert snap.t_us == t_arrival + 1000


@pytest.mark.parametrize("sp, why", [
    (Setpoint(NAN3, NAN3, NAN3), "no position"),
    (Setpoint((600.0, 0.0, 3.0), NAN3, NAN3), "GF_MAX_HOR_DIST"),
    (Setpoint((0.0, 0.0, 200.0), NAN3, NAN3), "GF_MAX_VER_DIST"),
    (Setpoint((0.0, 0.0, -1.0), NAN3, NAN3), "below the ground"),
    (Setpoint(NAN3, (0.0, 20.0, 0.0), NAN3), "MPC_XY_VEL_MAX"),
    (Setpoint(NAN3, (0.0, 0.0, 5.0), NAN3), "MPC_Z_VEL_MAX_UP"),
    (Setpoint(NAN3, NAN3, (0.0, 9.0, 0.0)), "MPC_ACC_HOR_MAX"),
])
def test_setpoints_beyond_the_limits_are_rejected_and_the_last_good_target_kept(sp, why):
    d = Driver(params=FlightParams(max_horizontal_m=500.0, max_altitude_m=120.0))  # a fence to cross (PX4: 0 = off)
    x, y, z = _hover_in_offboard(d)
    ref_before = d.fl.reference
    d.events = []
    res = d.do(d.fl.offboard_setpoint, sp)
    assert res.result == DENIED and why in res.text and "keeping the last good target" in res.text
    assert d.fl.reference == ref_before and d.events == []


def test_velocity_only_setpoints_track_a_velocity():
    d = Driver()
    _fly_to(d, 3.0)
    sp = Setpoint(NAN3, (1.0, 0.0, 0.0), NAN3)  # 1 m/s east, altitude held by its reference

    def stream(dd):
        if dd.t % 50_000 == 0:
            dd.do(dd.fl.offboard_setpoint, sp)
    d.do(d.fl.offboard_setpoint, sp)
    d.do(d.fl.set_mode, "OFFBOARD")
    d.run_until(d.t + 6_000_000, on_step=stream)
    assert d.snap.velocity_enu_m_s[0] == pytest.approx(1.0, abs=0.02)
    assert d.snap.position_enu_m[2] == pytest.approx(3.0, abs=0.05)


def _record_reached(d: Driver) -> list[int]:
    """The MISSION_ITEM_REACHED seqs the logic hands out, in order (its drain, observed)."""
    reached: list[int] = []
    orig_drain = d.fl.drain

    def drain():
        ev, tx, rc = orig_drain()
        reached.extend(rc)
        return ev, tx, rc
    d.fl.drain = drain
    return reached


def test_mission_items_in_order_with_stop_and_go():
    d = Driver()
    items = [MissionItem(0, NAV_TAKEOFF, (math.nan, math.nan, 3.0)),
             MissionItem(1, NAV_WAYPOINT, (5.0, 0.0, 3.0)),
             MissionItem(2, NAV_WAYPOINT, (5.0, 5.0, 3.0), param1=1.0),
             MissionItem(3, NAV_LAND, (0.0, 0.0, math.nan))]
    d.fl.set_mission(items)
    reached = _record_reached(d)
    assert d.do(d.fl.set_mode, "AUTO.MISSION").result == ACCEPTED
    assert d.do(d.fl.arm).result == ACCEPTED
    d.run_until(60_000_000)
    assert reached == [0, 1, 2, 3]
    assert d.snap.on_ground and not d.fl.armed
    assert math.hypot(*d.snap.position_enu_m[:2]) < 0.1


def test_a_missions_rtl_hands_over_to_auto_rtl_and_the_next_arm_does_not_fly_it_again():
    """PX4 flies a mission's RTL as RTL mode: the item is reached at once, the mission is
    complete (MISSION_STATE 5), and after the landing the vehicle is armable without the
    mission starting again (the issue: it stayed AUTO.MISSION and `arm throttle` re-flew it)."""
    d = Driver()
    d.fl.set_mission([MissionItem(0, NAV_TAKEOFF, (math.nan, math.nan, 3.0)),
                      MissionItem(1, NAV_WAYPOINT, (6.0, 0.0, 3.0)),
                      MissionItem(2, NAV_RETURN_TO_LAUNCH, (math.nan, math.nan, math.nan))])
    reached = _record_reached(d)
    assert d.do(d.fl.set_mode, "AUTO.MISSION").result == ACCEPTED
    assert d.do(d.fl.arm).result == ACCEPTED
    while 2 not in reached:
        assert d.t < 40_000_000, "the RTL item is never reached"
        d.run_until(d.t + 100_000)
    assert d.fl.mode == "AUTO.RTL" and d.fl.mission_state == 5 and not d.snap.on_ground
    d.run_until(d.t + 60_000_000)
    assert d.snap.on_ground and not d.fl.armed and d.fl.mode == "AUTO.LOITER"
    assert math.hypot(*d.snap.position_enu_m[:2]) < 0.2
    assert d.do(d.fl.arm).result == ACCEPTED
    d.run_until(d.t + 3_000_000)
    assert d.snap.on_ground and d.fl.mode == "AUTO.LOITER"  # armed on the ground, no mission flown
