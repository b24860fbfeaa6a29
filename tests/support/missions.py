"""A mission upload as a ground station does it (the MAVLink mission protocol), for the tests.

Items are pymavlink's own MISSION_ITEM_INT messages (fields seq, frame, command, ..., x, y, z).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as M

REQUESTS = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")


def item(seq: int, command: int, lat_deg: float = 0.0, lon_deg: float = 0.0, rel_alt_m: float = 0.0,
         p1: float = 0.0, p2: float = 0.0, frame: int | None = None) -> M.MAVLink_mission_item_int_message:
    """One item; DO_CHANGE_SPEED in MAV_FRAME_MISSION, the rest relative to home's altitude."""
    if frame is None:
        frame = M.MAV_FRAME_MISSION if command == M.MAV_CMD_DO_CHANGE_SPEED else M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, p1, p2, 0.0, math.nan,
                                              int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), rel_alt_m,
                                              M.MAV_MISSION_TYPE_MISSION)


def upload(c, items, *, expect: int | None = M.MAV_MISSION_ACCEPTED, count: int | None = None,
           stop_after: int | None = None, swap: bool = False, timeout: float = 15.0,
           mission_type: int = M.MAV_MISSION_TYPE_MISSION):
    """MISSION_COUNT, then answer each request with the item asked for, until the MISSION_ACK.

    ``expect``: the ACK type asserted (None: not checked); ``count``: announce another count;
    ``stop_after``: answer only that many requests, then go quiet and wait for the vehicle's
    verdict; ``swap``: answer the first request with item 1 instead of item 0; ``mission_type``:
    FENCE or RALLY uploads (the items must carry the same type).
    Returns (the MISSION_ACK, the number of items sent)."""
    c.mav.mission_count_send(1, 1, len(items) if count is None else count, mission_type)
    sent = 0
    while True:
        # this type's requests and ACK only: a late ACK of an earlier upload of another type is not ours
        m = c.wait(lambda m: m.get_type() in REQUESTS and getattr(m, "mission_type", 0) == mission_type, timeout,
                   "mission request or ack")
        if m.get_type() == "MISSION_ACK":
            assert expect is None or m.type == expect, (m.type, c.texts[-3:])
            return m, sent
        if stop_after is not None and sent >= stop_after:
            continue  # the client went quiet; keep listening for the vehicle's verdict
        seq = 1 if swap and sent == 0 else m.seq
        c.mav.send(items[seq])
        sent += 1
