"""MAVLink 2 framing without per-message objects.

pymavlink's ``msg.pack(mav)`` costs 4-6 µs a message (object construction, a header
object, two CRC calls).  The service sends ~650 messages per simulated second on its two
default links and must run >= 100x real time, so telemetry is built here instead:

* a :class:`Packer` per message type packs a payload straight from the field values with
  pymavlink's own ``struct.Struct`` (wire order, array lengths and CRC_EXTRA all come
  from the generated dialect, nothing is re-declared);
* a payload is packed once per loop iteration and shared by every link;
* a :class:`Framer` per link adds the header with that link's sequence number and the
  CRC (fastcrc); :meth:`Framer.frame_each` frames a loop iteration's telemetry for one link
  in one call, without a method call and two lookups per frame, and :meth:`Framer.frame`
  is the same code for one frame.  MAVLink 2 signing (docs/mavlink.md "Signing") belongs
  there: set ``sign`` to a callable that takes the unsigned frame (with
  INCOMPAT_FLAG_SIGNED set) and returns the 13-byte signature.

tests/unit/test_mavlink_codec.py (``test_every_packer_matches_pymavlink_byte_for_byte``) checks
every packer against pymavlink's own encoder, byte for byte.
"""

from __future__ import annotations

import struct
from typing import Callable, Iterable, Mapping, Sequence

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import common as mav

_HDR9 = struct.Struct("<BBBBBBHB")  # len, incompat, compat, seq, sysid, compid, msgid lo16, msgid hi8 (after 0xFD)
_HEAD = struct.Struct("<BBBBB5s")  # magic, len, incompat, compat, seq, then sysid, compid, msgid (per framer)
_CRC = struct.Struct("<H")
_EXTRA = [bytes((i,)) for i in range(256)]
MAGIC_V2 = 0xFD
INCOMPAT_SIGNED = 0x01
#: The CRC-16/MCRF4XX state from which the magic byte leads to the CRC's initial state 0xFFFF.
#: MAVLink's checksum leaves the magic byte out; started here, one fastcrc call runs over the
#: frame as built, magic byte first (no sliced or separate body: one bytes object fewer per
#: frame).  Found with fastcrc by a search of the 65536 states; checked at import.
_CRC_FROM_MAGIC = 0x3085
if mcrf4xx(bytes((MAGIC_V2,)), _CRC_FROM_MAGIC) != 0xFFFF:
    raise ImportError("wire._CRC_FROM_MAGIC does not lead the magic byte to 0xFFFF")
#: msgid -> CRC_EXTRA, from the dialect
_CRC_EXTRA = {msgid: cls.crc_extra for msgid, cls in mav.mavlink_map.items()}


class Packer:
    """Pack one message type's payload from values given in pymavlink's declared order
    (the order of ``MAVLink.<name>_encode``'s arguments)."""

    def __init__(self, cls: type):
        self.cls = cls
        self.msgid: int = cls.id
        self.name: str = cls.msgname
        self.crc_extra: int = cls.crc_extra
        self._struct = cls.unpacker
        n = len(cls.fieldnames)
        # cls.orders[i] = wire position of declared field i; we need the inverse
        decl_at_wire = [0] * n
        for i, w in enumerate(cls.orders):
            decl_at_wire[w] = i
        # numeric arrays are flattened into the struct's arguments; char arrays are one bytes
        # value ("50s")
        args = []
        for w, length in enumerate(cls.array_lengths):
            name = cls.ordered_fieldnames[w]
            is_array = length and cls.fieldtypes[cls.fieldnames.index(name)] != "char"
            args.append(("*" if is_array else "") + f"v{decl_at_wire[w]}")
        # The payload function is generated once per message type from pymavlink's own
        # definition (as collections.namedtuple generates its class): one call that packs the
        # declared-order values in wire order, with no reordering tuple or flattening loop at
        # run time (telemetry packs ~770 payloads per simulated second).
        params = ", ".join(f"v{i}" for i in range(n))
        src = (f"def payload({params}):\n"
               f"    return _pack({', '.join(args)}).rstrip(b'\\x00') or b'\\x00'\n")
        scope = {"_pack": self._struct.pack}
        exec(src, scope)  # noqa: S102  (source built above from pymavlink's field names only)
        #: ``payload(*values)``: the MAVLink 2 payload, trailing zeros trimmed (at least one
        #: byte kept), from values in declared order
        self.payload: Callable[..., bytes] = scope["payload"]


_PACKERS: dict[int, Packer] = {}


def packer(cls: type) -> Packer:
    p = _PACKERS.get(cls.id)
    if p is None:
        p = _PACKERS[cls.id] = Packer(cls)
    return p


def packer_by_id(msgid: int) -> Packer | None:
    cls = mav.mavlink_map.get(msgid)
    return packer(cls) if cls is not None else None


class Framer:
    """One link's outgoing MAVLink 2 framing: its own sequence numbers (clients count packet
    loss per link from them), system and component id."""

    def __init__(self, system_id: int, component_id: int = mav.MAV_COMP_ID_AUTOPILOT1):
        self.system_id = system_id
        self.component_id = component_id
        self.seq = 0
        self._tails: dict[int, bytes] = {}
        #: signing hook (docs/mavlink.md "Signing"): frame-with-signed-flag -> 13-byte signature, or None
        self.sign: Callable[[bytes], bytes] | None = None

    def frame(self, msgid: int, crc_extra: int, payload: bytes) -> bytes:
        """One frame of ``payload`` (``crc_extra``: the message's CRC_EXTRA, from the dialect)."""
        out: list[bytes] = []
        self._frame_each((msgid,), {msgid: (payload,)}, out, {msgid: crc_extra})
        return out[0]

    def frame_each(self, msgids: Iterable[int], payloads: Mapping[int, Sequence[bytes]], out: list[bytes]) -> None:
        """Append to ``out`` a frame of each of ``payloads[msgid]``, for each msgid in turn, one
        sequence number each: the telemetry path, one call per link and loop iteration
        (``payloads`` is :attr:`.codec.Telemetry.current`)."""
        self._frame_each(msgids, payloads, out, _CRC_EXTRA)

    def _frame_each(self, msgids, payloads, out, crc_extra) -> None:
        sign = self.sign
        flags = 0 if sign is None else INCOMPAT_SIGNED
        seq = self.seq
        tails = self._tails
        append = out.append
        head, crc, magic, crc_from_magic = _HEAD.pack, _CRC.pack, MAGIC_V2, _CRC_FROM_MAGIC
        try:
            for msgid in msgids:
                # the 5 header bytes that are the same for every frame of a message id on this
                # framer (sysid, compid, msgid)
                tail = tails.get(msgid)
                if tail is None:
                    tail = tails[msgid] = _HDR9.pack(0, 0, 0, 0, self.system_id, self.component_id,
                                                     msgid & 0xFFFF, msgid >> 16)[4:]
                extra = _EXTRA[crc_extra[msgid]]
                for payload in payloads[msgid]:
                    frame = head(magic, len(payload), flags, 0, seq, tail) + payload
                    frame += crc(mcrf4xx(extra, mcrf4xx(frame, crc_from_magic)))
                    seq = (seq + 1) & 0xFF
                    append(frame if sign is None else frame + sign(frame))
        finally:  # the numbers of the frames made stay used, whatever raised
            self.seq = seq

    def message(self, p: Packer, *values) -> bytes:
        return self.frame(p.msgid, p.crc_extra, p.payload(*values))
