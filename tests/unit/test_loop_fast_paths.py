"""The service loop's fast paths (issue 14) give what the plain forms gave: the flight logic's
next deadline as a running minimum, the endpoint's one-datagram send, the drain skipped when
the logic has nothing to hand over."""

from __future__ import annotations

import math

from tiltrotor_sitl.flight.types import ACCEPTED, Setpoint
from tiltrotor_sitl.mavlink.endpoint import LinkState, MavlinkEndpoint
from tiltrotor_sitl.mavlink.links import MAX_DATAGRAM
from support.flight_driver import Driver

NAN3 = (math.nan,) * 3


def _deadline_as_a_list(fl, t_us):
    """FlightLogic.next_deadline as it was written before the running minimum (the reference)."""
    cands = []
    plan = fl._plan
    if plan is not None:
        if plan.next_index < len(plan.pieces):
            cands.append(plan.pieces[plan.next_index].t_us)
        elif plan.t_end_us > t_us:
            cands.append(plan.t_end_us)
    if fl.mode == "OFFBOARD" and fl.armed and fl._last_setpoint_us is not None:
        cands.append(fl._last_setpoint_us + int(fl.params.offboard_loss_timeout_s * 1e6))
    if fl._failsafe_action_at_us is not None:
        cands.append(fl._failsafe_action_at_us)
    manual_loss_us = fl.manual_loss_deadline_us()
    if manual_loss_us is not None:
        cands.append(manual_loss_us)
    if fl.mission.state.name == "WAIT" and fl.mode == "AUTO.MISSION":
        cands.append(fl.mission.wait_until_us)
    disarm_us = fl.land_detector.disarm_deadline_us(fl.params)
    if fl.armed and disarm_us is not None:
        cands.append(disarm_us)
    cands = [c for c in cands if c > t_us]
    return min(cands) if cands else None


def test_next_deadline_is_the_earliest_candidate_through_takeoff_offboard_loss_and_landing():
    d = Driver()
    seen = set()

    def check(drv):
        for t in (drv.t - 1, drv.t, drv.t + 7_000):
            got = drv.fl.next_deadline(t)
            assert got == _deadline_as_a_list(drv.fl, t), (t, drv.fl.mode)
            seen.add(got is None)

    check(d)
    assert d.do(d.fl.arm).result == ACCEPTED
    check(d)
    assert d.do(d.fl.takeoff, 3.0).result == ACCEPTED
    d.run_until(d.t + 8_000_000, on_step=check)
    x, y, z = d.snap.position_enu_m
    d.do(d.fl.offboard_setpoint, Setpoint((x + 2.0, y, z), NAN3, NAN3))
    assert d.do(d.fl.set_mode, "OFFBOARD").result == ACCEPTED
    # the setpoints stop: the loss timer, the hold, the failsafe's land and the auto-disarm
    d.run_until(d.t + 30_000_000, on_step=check)
    assert not d.fl.armed and seen == {True, False}


def test_has_output_is_true_exactly_when_drain_has_something():
    d = Driver()
    assert not d.fl.has_output() and d.fl.drain() == ([], [], [])
    d.fl.arm(d.t, d.snap)
    assert d.fl.has_output()
    events, texts, reached = d.fl.drain()
    assert events or texts or reached
    assert not d.fl.has_output()


class _Link:
    """What flush needs of a link: peers, and the datagrams it was given."""

    def __init__(self):
        self.sent: list[bytes] = []

    def has_peers(self):
        return True

    def send(self, data):
        self.sent.append(data)


def _endpoint_with(link) -> MavlinkEndpoint:
    ep = MavlinkEndpoint.__new__(MavlinkEndpoint)  # flush uses only these
    ls = LinkState.__new__(LinkState)
    ls.link, ls.out, ls.pending, ls.pending_size = link, [], [], 0
    ep.links, ep.t_us, ep.coalesce_bytes = [ls], 0, 0
    ep.record = lambda t, frames, link=None: None
    return ep


def test_flush_sends_whole_frames_in_order_one_datagram_when_they_fit():
    frame = bytes(range(40))  # any bytes: flush never looks inside
    for n in (1, 10, MAX_DATAGRAM // 40, MAX_DATAGRAM // 40 + 1, 3 * MAX_DATAGRAM // 40 + 7):
        link = _Link()
        ep = _endpoint_with(link)
        frames = [frame[:39] + bytes((i % 256,)) for i in range(n)]
        ep.links[0].out = list(frames)
        ep.flush()
        assert b"".join(link.sent) == b"".join(frames)
        assert all(len(d) <= MAX_DATAGRAM and len(d) % 40 == 0 for d in link.sent)
        assert len(link.sent) == -(-n * 40 // (MAX_DATAGRAM // 40 * 40))
        assert ep.links[0].pending == [] and ep.links[0].pending_size == 0


def test_flush_holds_telemetry_until_a_datagram_is_full_when_coalescing():
    link = _Link()
    ep = _endpoint_with(link)
    ep.coalesce_bytes = 1000
    frame = b"\xfd" + bytes(39)
    for _ in range(24):  # 960 bytes: held
        ep.links[0].out = [frame]
        ep.flush(coalesce=True)
    assert link.sent == [] and ep.links[0].pending_size == 960
    ep.links[0].out = [frame]
    ep.flush(coalesce=True)
    assert link.sent == [frame * 25]
    ep.links[0].out = [frame]
    ep.flush()  # a reply path: everything pending goes at once
    assert link.sent[-1] == frame
