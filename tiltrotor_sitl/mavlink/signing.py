"""MAVLink 2 message signing: the vehicle's policy, as pure code (docs/mavlink.md "Signing").

What the MAVLink signing spec (mavlink.io, "Message Signing") fixes, and this module does:

* A signed MAVLink 2 frame has INCOMPAT_FLAG_SIGNED (0x01) set and a 13-byte trailer:
  link id (1 byte), timestamp (48 bits, little-endian, 10 µs units since 2015-01-01 00:00 GMT)
  and the signature, the first 48 bits of ``sha256(secret_key + frame_without_signature)``
  (header, payload, CRC, link id and timestamp).  MAVLink 1 cannot carry a signature.
* Replay protection: the last accepted timestamp is kept per stream, a stream being the tuple
  (system id, component id, link id).  A frame whose timestamp is not newer than its stream's
  last one is refused.  A stream seen for the first time is accepted only if its timestamp is
  at most one minute behind the local timestamp.
* The local timestamp starts at the wall clock (or later), goes up by one for every signed
  frame sent, and follows the newest accepted incoming timestamp.

What bounds the clock (README "Hardening report" class 3; the spec is silent, and one validly signed frame with a
timestamp of 2^48-1, or from a key holder whose clock is a year fast, used to move the local
timestamp without bound: every later GCS was then "more than a minute behind" and locked out,
and every frame the vehicle sent looked like a replay to clients that know the real time):

* an incoming timestamp more than ``MAX_AHEAD_TICKS`` (60 s) ahead of the wall clock is
  refused (``dropped_future``), so it moves neither its stream nor the local timestamp.  60 s
  mirrors the spec's one-minute tolerance behind: a ground station whose clock is up to a
  minute fast (not yet NTP-synced) still works, while no sender can push the vehicle more
  than a minute ahead;
* a stream seen for the first time is judged against ``min(local timestamp, wall clock)``:
  the local timestamp may lead the wall clock by up to that margin, and a key holder 59 s
  fast must not lock out a ground station 2 s slow;
* SETUP_SIGNING's ``initial_timestamp`` is clamped to the same margin;
* outgoing timestamps strictly increase (one per frame, never back, even when the wall
  clock steps back), so a poisoned stream recovers: after a far-future frame, a ground
  station with a sane clock connects at once.

The local timestamp reaches 2^48-1 only when the wall clock passes the year 2104; there it
stays (and outgoing frames repeat it), since the format has no room beyond.

What is policy (PX4's, which docs/mavlink.md "Signing" records):

* With a key set, only signed frames pass, except HEARTBEAT and RADIO_STATUS, which may come
  unsigned (a ground station without the key still sees and is seen by the vehicle).
* The key comes from a file or an environment variable at start (``signing_keys.py``), or from SETUP_SIGNING,
  which is accepted only while disarmed.  With no key set, SETUP_SIGNING is unauthenticated:
  PX4 takes a key from anyone then, which hands the vehicle to the first sender; here it is
  refused unless the service was started with ``--allow-setup-signing``.  With a key set, a
  SETUP_SIGNING must pass verification (it is signed with the current key), so key holders
  may change or clear it.  SETUP_SIGNING with an all-zero key and a zero
  timestamp turns signing off (as its message definition says), also only while disarmed.

Two differences from pymavlink's own ``MAVLink.check_signature``, both deliberate:

* the signature is verified *before* the stream's timestamp is recorded; pymavlink records
  it first, so a forged frame with a far-future timestamp would lock the real sender out;
* streams are remembered only once authenticated, so forged frames cannot grow the table.

Nothing here reads a clock or a socket: callers pass the wall time in (``timestamp_from_unix``).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import struct
from dataclasses import dataclass
from typing import Sequence

from .signing_keys import KEY_LEN

MSG_ID_HEARTBEAT = 0
MSG_ID_RADIO_STATUS = 109
MSG_ID_SETUP_SIGNING = 256
#: what may pass unsigned once a key is set (PX4's rule)
UNSIGNED_ALLOWED = frozenset({MSG_ID_HEARTBEAT, MSG_ID_RADIO_STATUS})
INCOMPAT_FLAG_SIGNED = 0x01
SIGNATURE_BLOCK_LEN = 13
#: 2015-01-01T00:00:00Z in Unix seconds, the signing timestamp's epoch
EPOCH_2015_UNIX_S = 1_420_070_400
TICKS_PER_S = 100_000  # the timestamp counts 10 µs
#: a new stream may start at most one minute behind the local timestamp
NEW_STREAM_WINDOW_TICKS = 60 * TICKS_PER_S
#: an accepted timestamp may lead the wall clock by at most this (see the module doc)
MAX_AHEAD_TICKS = 60 * TICKS_PER_S
MAX_TIMESTAMP = (1 << 48) - 1


def timestamp_from_unix(unix_s: float) -> int:
    """The signing timestamp (10 µs ticks since 2015-01-01 GMT) for a Unix time; 0 before 2015."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * TICKS_PER_S))


class Verdict(enum.Enum):
    """What the policy decided about one incoming frame."""

    NO_KEY = "signing off"
    SIGNED = "signed"
    UNSIGNED_ALLOWED = "unsigned, allowed (HEARTBEAT/RADIO_STATUS)"
    DROPPED_UNSIGNED = "unsigned"
    DROPPED_BAD_SIGNATURE = "bad signature"
    DROPPED_REPLAY = "replayed (old timestamp)"
    DROPPED_FUTURE = "timestamp too far ahead of the wall clock"

    @property
    def accepted(self) -> bool:
        return self in (Verdict.NO_KEY, Verdict.SIGNED, Verdict.UNSIGNED_ALLOWED)


@dataclass
class SigningCounters:
    accepted_signed: int = 0
    accepted_unsigned: int = 0
    dropped_unsigned: int = 0
    dropped_bad_signature: int = 0
    dropped_replay: int = 0
    dropped_future: int = 0
    signed_sent: int = 0
    key_changes: int = 0
    key_changes_refused: int = 0

    @property
    def dropped(self) -> int:
        return self.dropped_unsigned + self.dropped_bad_signature + self.dropped_replay + self.dropped_future


_COUNTER_OF = {
    Verdict.SIGNED: "accepted_signed",
    Verdict.UNSIGNED_ALLOWED: "accepted_unsigned",
    Verdict.DROPPED_UNSIGNED: "dropped_unsigned",
    Verdict.DROPPED_BAD_SIGNATURE: "dropped_bad_signature",
    Verdict.DROPPED_REPLAY: "dropped_replay",
    Verdict.DROPPED_FUTURE: "dropped_future",
}


@dataclass(frozen=True)
class FrameId:
    """Who sent a frame and what it is, read from its header."""

    msgid: int
    system_id: int
    component_id: int
    version: int
    signed: bool


def frame_id(frame: bytes) -> FrameId:
    """Header fields of one complete MAVLink frame (v1 0xFE or v2 0xFD)."""
    if frame[0] == 0xFD:
        if len(frame) < 12:
            raise ValueError("a MAVLink 2 frame has at least 12 bytes")
        signed = bool(frame[2] & INCOMPAT_FLAG_SIGNED)
        return FrameId(frame[7] | frame[8] << 8 | frame[9] << 16, frame[5], frame[6], 2, signed)
    if frame[0] == 0xFE:
        if len(frame) < 8:
            raise ValueError("a MAVLink 1 frame has at least 8 bytes")
        return FrameId(frame[5], frame[3], frame[4], 1, False)
    raise ValueError(f"not a MAVLink frame (magic byte 0x{frame[0]:02X})")


def signature_of(key: bytes, signed_part: bytes) -> bytes:
    """The 48-bit signature: sha256(key + header + payload + CRC + link id + timestamp)[:6]."""
    return hashlib.sha256(key + signed_part).digest()[:6]


@dataclass(frozen=True)
class SetupResult:
    accepted: bool
    #: one line for STATUSTEXT
    text: str


class SigningPolicy:
    """One vehicle's signing state, shared by all its links (so a frame captured on one link
    and replayed on another is refused too)."""

    def __init__(self, key: bytes | None = None, *, timestamp: int = 0, allow_setup_without_key: bool = False):
        """``timestamp``: the wall clock now (``timestamp_from_unix(time.time())``); the
        caller keeps it current with :meth:`advance_clock`.  ``allow_setup_without_key``:
        accept SETUP_SIGNING while no key is set (``run --allow-setup-signing``)."""
        if key is not None and (len(key) != KEY_LEN or key == bytes(KEY_LEN)):
            raise ValueError("a signing key is 32 bytes, not all zero")
        self._key = key
        self.allow_setup_without_key = allow_setup_without_key
        self.timestamp = min(max(0, timestamp), MAX_TIMESTAMP)
        #: the wall clock as a signing timestamp, as last given (it may step back; self.timestamp never does)
        self.wall_timestamp = self.timestamp
        #: (system id, component id, link id) -> last accepted timestamp
        self.streams: dict[tuple[int, int, int], int] = {}
        self.counters = SigningCounters()

    @property
    def enabled(self) -> bool:
        return self._key is not None

    @property
    def key(self) -> bytes | None:
        return self._key

    def advance_clock(self, unix_s: float) -> None:
        """Tell the policy the wall clock (call it now and then, and before verifying): the
        local timestamp is kept at least at it, and incoming timestamps are bounded by it."""
        self.wall_timestamp = min(timestamp_from_unix(unix_s), MAX_TIMESTAMP)
        self.timestamp = max(self.timestamp, self.wall_timestamp)

    @property
    def latest_acceptable(self) -> int:
        """The newest timestamp an incoming frame may carry: the wall clock + MAX_AHEAD_TICKS."""
        return min(self.wall_timestamp + MAX_AHEAD_TICKS, MAX_TIMESTAMP)

    # -- incoming ---------------------------------------------------------------------------
    def verify(self, frame: bytes) -> Verdict:
        """Decide about one complete frame whose CRC is already known good, and count it."""
        if self._key is None:
            return Verdict.NO_KEY
        fid = frame_id(frame)
        verdict = self._verify_signed(frame, fid) if fid.signed else Verdict.DROPPED_UNSIGNED
        if verdict is not Verdict.SIGNED and fid.msgid in UNSIGNED_ALLOWED:
            verdict = Verdict.UNSIGNED_ALLOWED
        self._count(verdict)
        return verdict

    def _count(self, verdict: Verdict) -> None:
        name = _COUNTER_OF.get(verdict)
        if name:
            setattr(self.counters, name, getattr(self.counters, name) + 1)

    def _verify_signed(self, frame: bytes, fid: FrameId) -> Verdict:
        if len(frame) < 12 + SIGNATURE_BLOCK_LEN:
            return Verdict.DROPPED_BAD_SIGNATURE
        trailer = frame[-SIGNATURE_BLOCK_LEN:]
        link_id = trailer[0]
        ts = int.from_bytes(trailer[1:7], "little")
        if not hmac.compare_digest(signature_of(self._key, frame[:-6]), trailer[7:]):
            return Verdict.DROPPED_BAD_SIGNATURE
        if ts > self.latest_acceptable:  # checked after the signature: only key holders are counted here
            return Verdict.DROPPED_FUTURE
        stream = (fid.system_id, fid.component_id, link_id)
        last = self.streams.get(stream)
        if last is not None:
            if ts <= last:
                return Verdict.DROPPED_REPLAY
        elif ts + NEW_STREAM_WINDOW_TICKS < min(self.timestamp, self.wall_timestamp):
            return Verdict.DROPPED_REPLAY
        self.streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        return Verdict.SIGNED

    # -- outgoing ---------------------------------------------------------------------------
    def trailer(self, frame: bytes, link_id: int = 0) -> bytes:
        """The 13-byte signature block for an outgoing MAVLink 2 frame whose header already has
        INCOMPAT_FLAG_SIGNED set and whose CRC is appended; advances the timestamp by one."""
        if self._key is None:
            raise RuntimeError("no signing key")
        if frame[0] != 0xFD or not frame[2] & INCOMPAT_FLAG_SIGNED:
            raise ValueError("only MAVLink 2 frames with INCOMPAT_FLAG_SIGNED set can be signed")
        self.timestamp = min(self.timestamp + 1, MAX_TIMESTAMP)
        block = struct.pack("<B", link_id & 0xFF) + self.timestamp.to_bytes(6, "little")
        self.counters.signed_sent += 1
        return block + signature_of(self._key, frame + block)

    # -- key management ---------------------------------------------------------------------
    def setup_signing(self, secret_key: Sequence[int] | bytes, initial_timestamp: int, *, armed: bool
                      ) -> SetupResult:
        """Apply a SETUP_SIGNING that is addressed to this vehicle and has passed :meth:`verify`."""
        if armed:
            self.counters.key_changes_refused += 1
            return SetupResult(False, "SETUP_SIGNING refused: armed (disarm to change the signing key)")
        if self._key is None and not self.allow_setup_without_key:
            self.counters.key_changes_refused += 1
            return SetupResult(False, "SETUP_SIGNING refused: no key is set, so anyone could take the vehicle over "
                                      "(start it with --allow-setup-signing to accept one, or --signing-key-file)")
        key = bytes(secret_key)
        if len(key) != KEY_LEN:
            self.counters.key_changes_refused += 1
            return SetupResult(False, f"SETUP_SIGNING refused: key of {len(key)} bytes, expected {KEY_LEN}")
        if key == bytes(KEY_LEN):
            if initial_timestamp != 0:
                self.counters.key_changes_refused += 1
                return SetupResult(False, "SETUP_SIGNING refused: all-zero key (send a zero timestamp too "
                                          "to turn signing off)")
            self._key = None
            self.streams.clear()
            self.counters.key_changes += 1
            return SetupResult(True, "Signing off (SETUP_SIGNING with a zero key)")
        self._key = key
        self.streams.clear()  # streams authenticated by the old key prove nothing now
        self.timestamp = max(self.timestamp, min(int(initial_timestamp), self.latest_acceptable))
        self.counters.key_changes += 1
        return SetupResult(True, "Signing key set by SETUP_SIGNING: unsigned messages are now dropped "
                                 "(except HEARTBEAT and RADIO_STATUS)")


def configure_mavlink(mav, policy: SigningPolicy, *, link_id: int = 0) -> None:
    """Make a pymavlink ``MAVLink`` object use ``policy``: its key, outgoing signing, the
    unsigned-message rule, and this module's replay checks and counters.

    pymavlink calls ``check_signature`` for signed frames and ``allow_unsigned_callback`` for
    unsigned frames and for signed ones that failed; an accepted frame decodes, a refused one
    raises ``MAVError("Invalid signature")`` from ``decode``.  Call again after the key changes."""
    sig = mav.signing
    sig.secret_key = policy.key
    sig.link_id = link_id
    sig.sign_outgoing = policy.enabled
    sig.timestamp = max(sig.timestamp, policy.timestamp)
    if not policy.enabled:
        sig.allow_unsigned_callback = None
        mav.__dict__.pop("check_signature", None)
        return
    failure: list[Verdict] = []

    def check_signature(msgbuf, src_system, src_component) -> bool:
        verdict = policy._verify_signed(bytes(msgbuf), frame_id(bytes(msgbuf)))
        sig.timestamp = policy.timestamp = max(sig.timestamp, policy.timestamp)
        if verdict is Verdict.SIGNED:
            policy._count(verdict)
            return True
        failure.append(verdict)
        return False

    def allow_unsigned(_mav, msg_id: int) -> bool:
        verdict = failure.pop() if failure else Verdict.DROPPED_UNSIGNED
        failure.clear()
        if msg_id in UNSIGNED_ALLOWED:
            verdict = Verdict.UNSIGNED_ALLOWED
        policy._count(verdict)
        return verdict.accepted

    sig.allow_unsigned_callback = allow_unsigned
    mav.check_signature = check_signature  # instance attribute: pymavlink calls self.check_signature


def redact_setup_signing(frame: bytes) -> bytes:
    """A SETUP_SIGNING frame with its secret key zeroed, for logs (the MAVLink spec: a key must
    never be logged).  The CRC is recomputed so that log readers still parse it; a signature
    is dropped (it cannot be valid for the changed bytes)."""
    from fastcrc.crc16 import mcrf4xx
    from pymavlink.dialects.v20 import common as mavlink2

    fid = frame_id(frame)
    if fid.msgid != MSG_ID_SETUP_SIGNING or fid.version != 2:
        return frame
    head = bytearray(frame[:10])
    head[2] &= ~INCOMPAT_FLAG_SIGNED & 0xFF
    payload = bytearray(frame[10:10 + frame[1]])
    # wire order: initial_timestamp (8 bytes), target_system, target_component, secret_key[32]
    payload[10:42] = bytes(len(payload[10:42]))
    body = bytes(head) + bytes(payload)
    crc = mcrf4xx(bytes((mavlink2.MAVLink_setup_signing_message.crc_extra,)), mcrf4xx(body[1:]))
    return body + struct.pack("<H", crc)
