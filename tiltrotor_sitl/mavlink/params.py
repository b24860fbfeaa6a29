"""The parameter protocol: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE.

The vehicle's table is service/param_table.py (names, types, wire encoding, validation);
this module only speaks the protocol, as PX4 does: a list request streams every parameter
(flushed every 32 frames so one request never holds the whole table in a link's queue), a
read by index or by name answers one PARAM_VALUE (an unknown one: a STATUSTEXT and no
answer), and a set answers with the value now in force, on every link when it changed.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mav

from ..flight.types import Severity
from ..service.param_table import decode_wire, encode_wire
from . import codec

#: PARAM_REQUEST_LIST flushes the link after this many queued frames
LIST_FLUSH_FRAMES = 32


def param_name(raw) -> str:
    """A param_id as sent (16 bytes, NUL-padded when shorter) -> the name."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()


class ParamProtocol:
    """One vehicle's parameter handling (the endpoint owns it; ``ep`` queues the replies)."""

    def __init__(self, endpoint):
        self.ep = endpoint

    def payload(self, name: str) -> bytes:
        store = self.ep.vehicle.params
        d = store.definition(name)
        return codec.param_value_payload(name, encode_wire(d, store.value(name)), d.mav_type, len(store),
                                         store.index(name))

    def send(self, ls, name: str) -> None:
        self.ep._queue(ls, mav.MAVLINK_MSG_ID_PARAM_VALUE, self.payload(name))

    def broadcast(self, name: str) -> None:
        """PX4 announces a change on every link."""
        payload = self.payload(name)
        for ls in self.ep.links:
            self.ep._queue(ls, mav.MAVLINK_MSG_ID_PARAM_VALUE, payload)

    # ---------------------------------------------------------------- messages
    def request_list(self, ls, msg) -> None:
        for name in self.ep.vehicle.params.names:
            self.send(ls, name)
            if len(ls.out) >= LIST_FLUSH_FRAMES:
                self.ep.flush()

    def request_read(self, ls, msg) -> None:
        v = self.ep.vehicle
        store = v.params
        if msg.param_index >= 0:
            d = store.by_index(msg.param_index)
            if d is None:
                v.say(Severity.WARNING, f"PARAM_REQUEST_READ: no parameter at index {msg.param_index}")
                return
            name = d.name
        else:
            name = param_name(msg.param_id)
            if store.definition(name) is None:
                v.say(Severity.WARNING, f"PARAM_REQUEST_READ: unknown parameter {name!r}")
                return
        self.send(ls, name)

    def set(self, ls, msg) -> None:
        v = self.ep.vehicle
        name = param_name(msg.param_id)
        d = v.params.definition(name)
        if d is None:
            v.say(Severity.WARNING, f"PARAM_SET refused: unknown parameter {name!r}")
            return
        if v.set_param(name, decode_wire(d, msg.param_value, msg.param_type)):
            self.broadcast(name)
        else:
            self.send(ls, name)  # the unchanged value
