"""Issue 11, class 9: missions iterate, never recurse, and a failed start leaves a sane state.

The found attack: 600 DO_CHANGE_SPEED items in a row raised RecursionError (each item that is
done at once started the next one from inside itself); the start was answered FAILED, yet the
vehicle was left armed in AUTO.MISSION, stuck at item 328.

* the pure logic against the real core: chains of every item that is done at once
  (DO_CHANGE_SPEED; LAND and RTL on the ground) far beyond Python's recursion limit, random
  mixes (hypothesis), and a start that fails (fault injected): arming disarms again, a mode
  switch holds in AUTO.LOITER;
* the real service over MAVLink (mission upload protocol, pymavlink): the found 600-item
  mission, chains of each kind up to the MAX_MISSION_ITEMS cap, the cap itself (one more is
  MAV_MISSION_NO_SPACE), empty missions.  DO_JUMP is supported (PX4's repeat counts, at most
  MAX_JUMP_REPEAT); a jump to itself is refused MAV_MISSION_INVALID_PARAM1, and a loop over
  instant items only is cut after MAX_INSTANT_PASSES (the vehicle holds).
"""

from __future__ import annotations

import math
import random
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from support.flight_driver import Driver
from support.missions import item, upload
from tiltrotor_sitl.flight.missions import MAX_INSTANT_PASSES
from tiltrotor_sitl.flight.types import (ACCEPTED, DO_CHANGE_SPEED, DO_JUMP, FAILED, MissionItem, NAV_LAND, NAV_LOITER_TIME,
                                         NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF, NAV_WAYPOINT)
from tiltrotor_sitl.mavlink.missions import MAX_JUMP_REPEAT, MAX_MISSION_ITEMS

NAN3 = (math.nan,) * 3
REPORT: list[str] = []


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "mission chains:", *REPORT]))


def _speed(seq: int, v: float = 3.0) -> MissionItem:
    return MissionItem(seq, DO_CHANGE_SPEED, NAN3, 1.0, v)


def _driver() -> Driver:
    """A Driver that keeps every MISSION_ITEM_REACHED the logic reports (in d.reached)."""
    d = Driver()
    d.reached = []
    drain = d.fl.drain

    def keep():
        ev, tx, rc = drain()
        d.reached.extend(rc)
        return ev, tx, rc
    d.fl.drain = keep
    return d


def _reached(d: Driver) -> list[int]:
    return d.reached


# ================================================================== the pure logic
@pytest.mark.parametrize("n", [sys.getrecursionlimit() // 3, 600, 5 * sys.getrecursionlimit(), 20_000])
def test_a_long_do_change_speed_chain_is_passed_in_a_loop(n):
    d = _driver()
    items = [_speed(i, 1.0 + (i % 7)) for i in range(n)] + [MissionItem(n, NAV_TAKEOFF, (math.nan, math.nan, 3.0))]
    d.fl.set_mission(items)
    assert d.do(d.fl.set_mode, "AUTO.MISSION").result == ACCEPTED
    assert d.do(d.fl.arm).result == ACCEPTED
    assert _reached(d) == list(range(n))
    assert d.fl.mission.current == n and d.fl.mission.state == "takeoff" and d.fl.armed
    assert d.fl.cruise_speed_m_s == 1.0 + ((n - 1) % 7)  # the last speed change holds
    REPORT.append(f"  pure logic: {n} DO_CHANGE_SPEED then TAKEOFF: all {n} reached, taking off")


@pytest.mark.parametrize("command", [NAV_LAND, NAV_RETURN_TO_LAUNCH])
def test_a_chain_of_land_or_rtl_on_the_ground_ends_at_the_first(command):
    d = _driver()
    d.fl.set_mission([MissionItem(i, command, (0.0, 0.0, math.nan)) for i in range(5000)])
    assert d.do(d.fl.set_mode, "AUTO.MISSION").result == ACCEPTED
    assert d.do(d.fl.arm).result == ACCEPTED
    assert _reached(d) == [0] and d.fl.mission.state == "done"


def test_a_do_jump_loop_over_instant_items_only_is_cut_and_the_vehicle_holds():
    d = _driver()
    # eleven jumps back to a speed change, 1000 repeats each: ~77 000 passes if nothing cut them
    d.fl.set_mission([_speed(0), *(MissionItem(i, DO_JUMP, NAN3, 0.0, float(MAX_JUMP_REPEAT)) for i in range(1, 12))])
    assert d.do(d.fl.set_mode, "AUTO.MISSION").result == ACCEPTED
    assert d.do(d.fl.arm).result == ACCEPTED
    assert d.fl.mission.state == "done" and any("DO_JUMP loop" in t for _, t in d.texts), d.texts[-3:]
    assert len(_reached(d)) <= 12 + MAX_INSTANT_PASSES
    REPORT.append(f"  pure logic: a DO_JUMP loop over DO_CHANGE_SPEED only: cut after {MAX_INSTANT_PASSES} passes")


ITEM = st.sampled_from(["speed", "land", "rtl", "waypoint_here", "loiter_time_0"])


def _make(kind: str, seq: int) -> MissionItem:
    return {"speed": lambda: _speed(seq),
            "land": lambda: MissionItem(seq, NAV_LAND, (0.0, 0.0, math.nan)),
            "rtl": lambda: MissionItem(seq, NAV_RETURN_TO_LAUNCH, (0.0, 0.0, math.nan)),
            "waypoint_here": lambda: MissionItem(seq, NAV_WAYPOINT, (math.nan, math.nan, 3.0)),
            "loiter_time_0": lambda: MissionItem(seq, NAV_LOITER_TIME, (math.nan, math.nan, 3.0))}[kind]()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(ITEM, st.integers(1, 400)), min_size=1, max_size=6))
def test_random_mixes_start_without_raising_and_report_a_prefix(runs):
    kinds = [k for k, n in runs for _ in range(n)]
    d = _driver()
    d.fl.set_mission([_make(k, i) for i, k in enumerate(kinds)])
    assert d.do(d.fl.set_mode, "AUTO.MISSION").result == ACCEPTED
    assert d.do(d.fl.arm).result == ACCEPTED
    got = _reached(d)
    assert got == list(range(len(got)))  # in order, none skipped, none twice
    first_nav = next((i for i, k in enumerate(kinds) if k != "speed"), None)
    if first_nav is None:
        assert got == list(range(len(kinds))) and d.fl.mission.state == "done"
    elif kinds[first_nav] in ("land", "rtl"):  # on the ground: done at once, and the mission ends there
        assert got == list(range(first_nav + 1)) and d.fl.mission.state == "done"
    else:  # a position item on the ground: PX4 takes off first
        assert got == list(range(first_nav)) and d.fl.mission.state == "takeoff_implicit"


def _broken(d: Driver) -> None:
    """Fault injection: the first position item raises (as the recursion did), to show what the
    guard leaves behind whatever the cause."""
    def boom(*_a, **_k):
        raise RuntimeError("injected")
    d.fl._goto = boom


def test_a_failed_start_on_arming_disarms_again_and_keeps_the_mode():
    d = _driver()
    d.fl.set_mission([_speed(0), MissionItem(1, NAV_TAKEOFF, (math.nan, math.nan, 3.0))])
    assert d.do(d.fl.set_mode, "AUTO.MISSION").result == ACCEPTED
    _broken(d)
    res = d.do(d.fl.arm)
    assert res.result == FAILED and "item 1" in res.text and "disarmed" in res.text, res
    assert not d.fl.armed and d.fl.mode == "AUTO.MISSION" and d.fl._plan is None
    d.run_until(d.t + 2_000_000)
    assert d.snap.on_ground and not d.fl.armed


def test_a_failed_start_in_the_air_holds_in_loiter_armed():
    d = _driver()
    assert d.do(d.fl.arm).result == ACCEPTED
    assert d.do(d.fl.takeoff, 3.0).result == ACCEPTED
    d.run_until(d.t + 8_000_000)
    d.fl.set_mission([MissionItem(0, NAV_WAYPOINT, (5.0, 0.0, 3.0))])
    _broken(d)
    res = d.do(d.fl.set_mode, "AUTO.MISSION")
    assert res.result == FAILED and "holding in AUTO.LOITER" in res.text, res
    assert d.fl.mode == "AUTO.LOITER" and d.fl.armed
    del d.fl._goto  # the hold is flown by the unbroken logic
    d.run_until(d.t + 3_000_000)
    assert not d.snap.on_ground and d.snap.position_enu_m[2] == pytest.approx(3.0, abs=0.3)


# ================================================================== the real service


SERVICE = dict(speedup=40, profile="minimal")  # the module's service (conftest ``svc``)


def _mission_current(c):
    """MISSION_CURRENT now (REQUEST_MESSAGE: the minimal profile does not stream it)."""
    c.last.pop("MISSION_CURRENT", None)
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_MISSION_CURRENT).result == M.MAV_RESULT_ACCEPTED
    return c.last.get("MISSION_CURRENT") or c.wait_type("MISSION_CURRENT", 10)


def _fly(svc, items, what: str, *, airborne: bool) -> None:
    """Upload, AUTO.MISSION, arm: accepted, every item reached in order, landed and disarmed."""
    c = svc.client
    upload(c, items)
    reached: list[int] = []
    c.listeners.append(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and reached.append(m.seq))
    try:
        assert c.set_mode("MISSION").result == M.MAV_RESULT_ACCEPTED
        ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED, (ack, c.texts[-3:])
        c.wait(lambda m: m.get_type() == "HEARTBEAT" and c.armed(), 10, "armed")
        c.wait(lambda m: m.get_type() == "HEARTBEAT" and not c.armed(), 120, "landed and disarmed")
        cur = _mission_current(c)
    finally:
        c.listeners.pop()
    assert svc.alive()
    assert cur.total == len(items) and cur.mission_state == M.MISSION_STATE_COMPLETE, cur
    # over UDP a Python client at 40x may miss a few of a burst; what arrived is in order
    assert reached == sorted(set(reached)) and reached[-1] == len(items) - 1, reached[-5:]
    assert not any("RecursionError" in t for _, _, t in c.texts)
    REPORT.append(f"  service: {what}: accepted, flown to item {cur.seq}, MISSION_STATE complete, disarmed; "
                  f"{len(reached)}/{len(items)} MISSION_ITEM_REACHED received")


def test_the_found_attack_600_do_change_speed(svc):
    items = [item(i, M.MAV_CMD_DO_CHANGE_SPEED, p2=2.0 + i % 3, p1=1.0) for i in range(600)]
    items += [item(600, M.MAV_CMD_NAV_TAKEOFF, rel_alt_m=3.0, p1=1.0), item(601, M.MAV_CMD_NAV_LAND, p1=1.0)]
    _fly(svc, items, "600 DO_CHANGE_SPEED + TAKEOFF + LAND", airborne=True)


@pytest.mark.parametrize("kind, n", [("DO_CHANGE_SPEED", MAX_MISSION_ITEMS - 1), ("LAND", MAX_MISSION_ITEMS),
                                     ("RETURN_TO_LAUNCH", MAX_MISSION_ITEMS), ("mix", MAX_MISSION_ITEMS)])
def test_chains_up_to_the_cap(svc, kind, n):
    rng = random.Random(n)
    if kind == "DO_CHANGE_SPEED":
        items = [item(i, M.MAV_CMD_DO_CHANGE_SPEED, p2=3.0, p1=1.0) for i in range(n)] + [item(n, M.MAV_CMD_NAV_LAND, p1=1.0)]
    elif kind == "mix":  # speed changes, then a takeoff, speed changes in the air, a land
        cmds = [M.MAV_CMD_DO_CHANGE_SPEED] * (n // 2 - 1) + [M.MAV_CMD_NAV_TAKEOFF] + \
               [M.MAV_CMD_DO_CHANGE_SPEED] * (n - n // 2 - 1) + [M.MAV_CMD_NAV_LAND]
        items = [item(i, c_, rel_alt_m=3.0 if c_ == M.MAV_CMD_NAV_TAKEOFF else 0.0, p2=rng.uniform(1, 8), p1=1.0)
                 for i, c_ in enumerate(cmds)]
    else:
        cmd = getattr(M, f"MAV_CMD_NAV_{kind}")
        items = [item(i, cmd, p1=1.0) for i in range(n)]
    if kind in ("LAND", "RETURN_TO_LAUNCH"):  # on the ground the first one ends the mission
        c = svc.client
        upload(c, items)
        assert c.set_mode("MISSION").result == M.MAV_RESULT_ACCEPTED
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        c.wait(lambda m: m.get_type() == "HEARTBEAT" and not c.armed(), 60, "auto disarm")
        cur = _mission_current(c)
        assert cur.seq == 0 and cur.total == n and cur.mission_state == M.MISSION_STATE_COMPLETE and svc.alive()
        REPORT.append(f"  service: {n} x {kind} on the ground: item 0 ends the mission, disarmed")
        return
    _fly(svc, items, f"{len(items)} items ({kind})", airborne=kind == "mix")


def test_the_cap_and_empty_missions(svc):
    c = svc.client
    c.texts.clear()
    upload(c, [], expect=M.MAV_MISSION_NO_SPACE, count=MAX_MISSION_ITEMS + 1)
    c.wait(lambda m: any("at most" in t for _, _, t in c.texts), 5, "the NO_SPACE reason")
    assert any(f"{MAX_MISSION_ITEMS + 1} items, at most {MAX_MISSION_ITEMS}" in t for _, _, t in c.texts)
    upload(c, [item(0, M.MAV_CMD_DO_JUMP, p1=0.0, p2=1.0)], expect=M.MAV_MISSION_INVALID_PARAM1)  # to itself
    upload(c, [])  # an empty mission: accepted, nothing to fly
    assert c.set_mode("LOITER").result == M.MAV_RESULT_ACCEPTED
    assert c.set_mode("MISSION").result == M.MAV_RESULT_DENIED
    assert c.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_DENIED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    assert svc.alive()
    REPORT.append(f"  service: {MAX_MISSION_ITEMS + 1} items: NO_SPACE with a STATUSTEXT; DO_JUMP: UNSUPPORTED; "
                  f"empty mission: accepted, MISSION mode and MISSION_START denied")
