"""Inputs for the fuzz campaigns against the vehicle's MAVLink ports.

Two families, for two jobs:

* **hypothesis strategies** (``valid_frames``, ``bad_crc_frames``, ``truncated_frames``,
  ``oversized_frames``, ``random_datagrams``, ``mixed_datagrams``): property tests and
  campaigns that want shrinking and hypothesis' edge values (NaN, ±Inf, 0, extremes);
* a seeded :class:`FrameFactory` that makes the same kinds of input fast and reproducibly,
  for floods (10k datagrams/s leaves no time for hypothesis' per-example machinery).

Every message comes from pymavlink's generated classes: their ``fieldtypes`` and
``array_lengths`` say what each field holds, so no message is written out by hand.  MAVLink 2
frames are packed by the v20 dialect; MAVLink 1 frames by the v10 dialect, which knows the
MAVLink 1 wire layout (ids < 256, no extension fields).
"""

from __future__ import annotations

import random
import socket
import struct
import time
from dataclasses import dataclass
from typing import Callable, Iterable

from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as v10
from pymavlink.dialects.v20 import common as v20

#: (min, max) of every MAVLink integer type
INT_RANGES: dict[str, tuple[int, int]] = {
    "int8_t": (-(1 << 7), (1 << 7) - 1),
    "uint8_t": (0, (1 << 8) - 1),
    "uint8_t_mavlink_version": (0, (1 << 8) - 1),
    "int16_t": (-(1 << 15), (1 << 15) - 1),
    "uint16_t": (0, (1 << 16) - 1),
    "int32_t": (-(1 << 31), (1 << 31) - 1),
    "uint32_t": (0, (1 << 32) - 1),
    "int64_t": (-(1 << 63), (1 << 63) - 1),
    "uint64_t": (0, (1 << 64) - 1),
}
#: float widths in bits
FLOAT_WIDTHS = {"float": 32, "double": 64}

CLIENT_SYSID = 255  # a GCS, as QGC and MAVProxy present themselves
CLIENT_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER


def message_classes(dialect=v20) -> list[type]:
    """Every message class of a dialect, by id."""
    return [dialect.mavlink_map[i] for i in sorted(dialect.mavlink_map)]


def v1_capable(cls: type) -> bool:
    """MAVLink 1 carries only ids < 256 (and the v10 dialect must know the message)."""
    return cls.id < 256 and cls.id in v10.mavlink_map


def _fields(cls: type) -> list[tuple[str, str, int]]:
    """(name, type, array length or 0) in the constructor's (declared) order."""
    wire_len = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    return [(name, ftype, wire_len[name]) for name, ftype in zip(cls.fieldnames, cls.fieldtypes)]


def mav_encoder(dialect=v20, sysid: int = CLIENT_SYSID, compid: int = CLIENT_COMPID):
    return dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def pack(msg, mav) -> bytes:
    """A frame of ``msg`` packed by ``mav``; the sequence number advances as a real sender's does."""
    frame = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return frame


def field_value(msg, name: str):
    """A field as packed: pymavlink keeps char fields' bytes in ``_<name>_raw`` (the public
    attribute is a decoded str)."""
    return getattr(msg, f"_{name}_raw", getattr(msg, name))


def _v1_twin(msg):
    """The same message built from the v10 dialect's class (base fields only)."""
    cls1 = v10.mavlink_map[type(msg).id]  # not msg.id: some messages have a field named "id"
    return cls1(*(field_value(msg, name) for name in cls1.fieldnames))


# --- frame surgery -------------------------------------------------------------------------
def header_len(frame: bytes) -> int:
    return 10 if frame[0] == v20.PROTOCOL_MARKER_V2 else 6


def crc_offset(frame: bytes) -> int:
    signed = frame[0] == v20.PROTOCOL_MARKER_V2 and frame[2] & v20.MAVLINK_IFLAG_SIGNED
    return len(frame) - 2 - (v20.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)


def with_bad_crc(frame: bytes, xor: int = 0x5A5A) -> bytes:
    """The frame with its CRC changed (``xor`` must be non-zero): every decoder must refuse it."""
    if not xor & 0xFFFF:
        raise ValueError("xor must change the CRC")
    i = crc_offset(frame)
    (crc,) = struct.unpack_from("<H", frame, i)
    return frame[:i] + struct.pack("<H", crc ^ (xor & 0xFFFF)) + frame[i + 2:]


def truncate(frame: bytes, keep: int) -> bytes:
    """The first ``keep`` bytes (0 <= keep < len)."""
    if not 0 <= keep < len(frame):
        raise ValueError(f"keep={keep} must be shorter than the frame ({len(frame)} bytes)")
    return frame[:keep]


def recrc(frame: bytes, crc_extra: int) -> bytes:
    """Recompute the CRC of an (unsigned) frame after its header or payload was changed."""
    from pymavlink.generator.mavcrc import x25crc

    body = bytearray(frame[:-2])
    c = x25crc(body[1:])
    c.accumulate(bytes((crc_extra,)))
    return bytes(body) + struct.pack("<H", c.crc)


def oversize(frame: bytes, crc_extra: int, extra: bytes) -> bytes:
    """An unsigned frame whose payload is longer than its message's (length byte and CRC made
    consistent), up to the 255-byte limit: MAVLink 2 receivers must truncate, MAVLink 1 ones too."""
    hl = header_len(frame)
    payload = frame[hl:-2] + extra
    payload = payload[:255]
    head = bytearray(frame[:hl])
    head[1] = len(payload)
    if hl == 10:
        head[2] &= ~v20.MAVLINK_IFLAG_SIGNED & 0xFF
    return recrc(bytes(head) + payload + b"\0\0", crc_extra)


# --- hypothesis strategies ------------------------------------------------------------------
def _scalar_strategy(ftype: str) -> st.SearchStrategy:
    if ftype in FLOAT_WIDTHS:
        return st.floats(width=FLOAT_WIDTHS[ftype], allow_nan=True, allow_infinity=True)
    lo, hi = INT_RANGES[ftype]
    return st.integers(lo, hi)


def _field_strategy(name: str, ftype: str, length: int, targets: st.SearchStrategy | None):
    if ftype == "char":
        return st.binary(max_size=length)
    if name == "target_system" and targets is not None:
        return targets
    one = _scalar_strategy(ftype)
    return st.lists(one, min_size=length, max_size=length) if length else one


def message_strategy(cls: type, targets: st.SearchStrategy | None = None) -> st.SearchStrategy:
    """Instances of ``cls`` with arbitrary field values (``targets`` overrides ``target_system``)."""
    parts = [_field_strategy(n, t, l, targets) for n, t, l in _fields(cls)]
    return st.tuples(*parts).map(lambda values: cls(*values))


@dataclass(frozen=True)
class Frame:
    """A generated frame and what it is meant to be."""

    data: bytes
    msgid: int
    version: int  # 1 or 2
    crc_extra: int


def valid_frames(dialect=v20, *, ids: Iterable[int] | None = None, versions=(1, 2),
                 targets: st.SearchStrategy | None = None,
                 exclude: Iterable[int] = ()) -> st.SearchStrategy[Frame]:
    """Well-formed frames (correct length and CRC) of any message id, MAVLink 1 where the id allows."""
    excluded = set(exclude)
    classes = [c for c in message_classes(dialect)
               if c.id not in excluded and (ids is None or c.id in set(ids))]
    if not classes:
        raise ValueError("no message classes left to generate")

    @st.composite
    def one(draw):
        cls = draw(st.sampled_from(classes))
        msg = draw(message_strategy(cls, targets))
        allowed = [v for v in versions if v == 2 or v1_capable(cls)]
        if not allowed:
            allowed = [2]
        version = draw(st.sampled_from(allowed))
        if version == 1:
            data = pack(_v1_twin(msg), mav_encoder(v10))
        else:
            data = pack(msg, mav_encoder(dialect))
        return Frame(data, cls.id, version, cls.crc_extra)

    return one()


def bad_crc_frames(**kw) -> st.SearchStrategy[Frame]:
    return st.tuples(valid_frames(**kw), st.integers(1, 0xFFFF)).map(
        lambda t: Frame(with_bad_crc(t[0].data, t[1]), t[0].msgid, t[0].version, t[0].crc_extra))


def truncated_frames(**kw) -> st.SearchStrategy[bytes]:
    @st.composite
    def one(draw):
        f = draw(valid_frames(**kw))
        return truncate(f.data, draw(st.integers(0, len(f.data) - 1)))

    return one()


def oversized_frames(**kw) -> st.SearchStrategy[Frame]:
    @st.composite
    def one(draw):
        f = draw(valid_frames(**kw))
        extra = draw(st.binary(min_size=1, max_size=255))
        return Frame(oversize(f.data, f.crc_extra, extra), f.msgid, f.version, f.crc_extra)

    return one()


def random_datagrams(max_size: int = 2048) -> st.SearchStrategy[bytes]:
    """Arbitrary bytes, plus bytes that start like a frame (a magic byte) so the splitter is exercised."""
    magic = st.sampled_from([b"\xfd", b"\xfe"])
    return st.one_of(st.binary(min_size=1, max_size=max_size),
                     st.tuples(magic, st.binary(max_size=max_size)).map(b"".join))


def mixed_datagrams(max_frames: int = 8, **kw) -> st.SearchStrategy[bytes]:
    """Several frames in one datagram, MAVLink 1 and 2 mixed, some broken, with garbage between."""
    piece = st.one_of(valid_frames(**kw).map(lambda f: f.data),
                      bad_crc_frames(**kw).map(lambda f: f.data),
                      truncated_frames(**kw),
                      st.binary(max_size=40))
    return st.lists(piece, min_size=1, max_size=max_frames).map(b"".join)


# --- seeded factory for bulk and floods -----------------------------------------------------
def _random_scalar(rng: random.Random, ftype: str):
    if ftype in FLOAT_WIDTHS:
        r = rng.random()
        if r < 0.05:
            return rng.choice([float("nan"), float("inf"), float("-inf"), 0.0, -0.0])
        if ftype == "float":
            return struct.unpack("<f", struct.pack("<I", rng.getrandbits(32)))[0]
        return struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0]
    lo, hi = INT_RANGES[ftype]
    if rng.random() < 0.1:
        return rng.choice([lo, hi, 0])
    return rng.randint(lo, hi)


class FrameFactory:
    """Reproducible fuzz inputs from one seed (``random.Random``)."""

    def __init__(self, seed: int = 0, dialect=v20, *, targets: Callable[[random.Random], int] | None = None,
                 exclude: Iterable[int] = ()):
        self.rng = random.Random(seed)
        self.dialect = dialect
        self.classes = [c for c in message_classes(dialect) if c.id not in set(exclude)]
        self._targets = targets
        self._mav2 = mav_encoder(dialect)
        self._mav1 = mav_encoder(v10)

    def message(self, cls: type | None = None):
        cls = cls or self.rng.choice(self.classes)
        values = []
        for name, ftype, length in _fields(cls):
            if ftype == "char":
                values.append(bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(0, length))))
            elif name == "target_system" and self._targets is not None:
                values.append(self._targets(self.rng))
            elif length:
                values.append([_random_scalar(self.rng, ftype) for _ in range(length)])
            else:
                values.append(_random_scalar(self.rng, ftype))
        return cls(*values)

    def valid(self, cls: type | None = None, version: int | None = None) -> Frame:
        msg = self.message(cls)
        cls = type(msg)
        if version is None:
            version = self.rng.choice((1, 2)) if v1_capable(cls) else 2
        if version == 1:
            if not v1_capable(cls):
                raise ValueError(f"{cls.msgname} (id {cls.id}) cannot be sent as MAVLink 1")
            data = pack(_v1_twin(msg), self._mav1)
        else:
            data = pack(msg, self._mav2)
        return Frame(data, cls.id, version, cls.crc_extra)

    def bad_crc(self) -> bytes:
        return with_bad_crc(self.valid().data, self.rng.randint(1, 0xFFFF))

    def truncated(self) -> bytes:
        f = self.valid().data
        return truncate(f, self.rng.randrange(len(f)))

    def oversized(self) -> bytes:
        f = self.valid()
        extra = bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(1, 255)))
        return oversize(f.data, f.crc_extra, extra)

    def random_datagram(self, max_size: int = 2048) -> bytes:
        n = self.rng.randint(1, max_size)
        data = self.rng.getrandbits(8 * n).to_bytes(n, "little")
        if self.rng.random() < 0.5:  # look like the start of a frame
            data = bytes((self.rng.choice((0xFD, 0xFE)),)) + data[1:]
        return data

    def huge_datagram(self, size: int = 65000) -> bytes:
        """Close to the largest UDP datagram: many frames and garbage."""
        out = bytearray()
        while len(out) < size:
            out += self.any_piece()
        return bytes(out[:size])

    def any_piece(self) -> bytes:
        return self.rng.choice((lambda: self.valid().data, self.bad_crc, self.truncated,
                                self.oversized, lambda: self.random_datagram(64)))()

    def mixed_datagram(self, max_frames: int = 8) -> bytes:
        return b"".join(self.any_piece() for _ in range(self.rng.randint(1, max_frames)))


@dataclass(frozen=True)
class FloodResult:
    sent: int
    send_errors: int
    elapsed_s: float

    @property
    def rate_hz(self) -> float:
        return self.sent / self.elapsed_s if self.elapsed_s > 0 else 0.0


def flood(sock: socket.socket, addr: tuple[str, int], datagrams: list[bytes], *,
          rate_hz: float = 10_000.0, duration_s: float = 1.0) -> FloodResult:
    """Send ``datagrams`` round-robin to ``addr`` at ``rate_hz`` for ``duration_s`` (wall time).

    Sending is paced in bursts of 1 ms worth of datagrams, so the rate holds without a sleep
    per datagram (a sleep costs more than 100 µs)."""
    if not datagrams:
        raise ValueError("nothing to send")
    burst = max(1, int(rate_hz / 1000))
    n_total = int(rate_hz * duration_s)
    sent = errors = 0
    i = 0
    sendto = sock.sendto
    t0 = time.perf_counter()
    while sent + errors < n_total:
        for _ in range(min(burst, n_total - sent - errors)):
            try:
                sendto(datagrams[i], addr)
                sent += 1
            except OSError:  # ENOBUFS/ECONNREFUSED: the network said no, count it
                errors += 1
            i = (i + 1) % len(datagrams)
        due = t0 + (sent + errors) / rate_hz
        pause = due - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
    return FloodResult(sent, errors, time.perf_counter() - t0)
