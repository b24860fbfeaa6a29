"""The mission upload's timing is PX4's (mavlink/missions.py module doc): the missing item is
asked for again every RETRY_S of wall time, the upload is cancelled PROTOCOL_TIMEOUT_S after the
last message received, and a repeat of the item just stored is ignored."""

from __future__ import annotations

from types import SimpleNamespace

from pymavlink.dialects.v20 import common as M

from tiltrotor_sitl.mavlink.missions import PROTOCOL_TIMEOUT_S, RETRY_S, MissionProtocol

SRC = (255, 190)


class _Endpoint:
    def __init__(self):
        self.sent: list[tuple] = []
        self.texts: list[str] = []
        self.vehicle = SimpleNamespace(say=lambda sev, text: self.texts.append(text))

    def reply(self, link, msgid, sysid, compid, *fields):
        self.sent.append((msgid, *fields))


def _msg(mav_msg):
    mav_msg._header = SimpleNamespace(srcSystem=SRC[0], srcComponent=SRC[1])  # as pymavlink's decoder sets it
    return mav_msg


def _item(seq: int):
    return _msg(M.MAVLink_mission_item_int_message(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                   M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 473977420, 85455940, 3.0,
                                                   M.MAV_MISSION_TYPE_MISSION))


def _requests(ep):
    return [f[1] for f in ep.sent if f[0] == M.MAVLINK_MSG_ID_MISSION_REQUEST_INT]


def test_a_silent_client_is_asked_again_every_250_ms_and_cancelled_5_s_after_its_last_message():
    ep = _Endpoint()
    mp = MissionProtocol(ep)
    mp.handle(None, _msg(M.MAVLink_mission_count_message(1, 1, 3, M.MAV_MISSION_TYPE_MISSION)), 100.0)
    mp.handle(None, _item(0), 100.1)
    assert _requests(ep) == [0, 1]
    mp.handle(None, _item(0), 100.2)  # the answer to a request sent twice: ignored, no new request
    assert _requests(ep) == [0, 1]
    mp.tick(100.1 + RETRY_S - 0.01)
    assert _requests(ep) == [0, 1]
    t = 100.1 + RETRY_S
    while t < 100.2 + PROTOCOL_TIMEOUT_S - 1e-6:  # the repeat at 100.2 was heard: the time-out counts from it
        mp.tick(t)
        assert mp.busy, t
        t += 0.01
    asked_again = _requests(ep)[2:]
    assert set(asked_again) == {1} and len(asked_again) == int((PROTOCOL_TIMEOUT_S + 0.1) / RETRY_S)
    mp.tick(100.2 + PROTOCOL_TIMEOUT_S)
    assert not mp.busy
    assert ep.sent[-1] == (M.MAVLINK_MSG_ID_MISSION_ACK, M.MAV_MISSION_OPERATION_CANCELLED, M.MAV_MISSION_TYPE_MISSION)
    assert ep.texts == ["Mission upload timed out"]


def test_an_item_out_of_order_is_answered_with_a_request_for_the_one_needed():
    ep = _Endpoint()
    mp = MissionProtocol(ep)
    mp.handle(None, _msg(M.MAVLink_mission_count_message(1, 1, 3, M.MAV_MISSION_TYPE_MISSION)), 0.0)
    mp.handle(None, _item(2), 0.05)
    assert _requests(ep) == [0, 0]
    mp.tick(0.05 + RETRY_S - 0.01)  # that request was just sent: no retry yet
    assert _requests(ep) == [0, 0]
