"""The fast telemetry path (mavlink/codec.py Telemetry, mavlink/wire.py Framer.frame_each) makes
the same bytes as the code path it replaced (tests/support/telemetry_reference.py), for random
snapshot sequences, and frame_each frames exactly as frame does, signed or not."""

from __future__ import annotations

import math
import random
import struct
from types import SimpleNamespace

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mav

from support.telemetry_reference import ReferenceTelemetry
from tiltrotor_sitl.core.geodesy import Home, LocalGeodetic
from tiltrotor_sitl.core.params import SimConfig
from tiltrotor_sitl.core.sensors import Measured
from tiltrotor_sitl.core.snapshot import ExitReason, Snapshot
from tiltrotor_sitl.flight.orbit import Orbit, OrbitYaw
from tiltrotor_sitl.mavlink import codec
from tiltrotor_sitl.mavlink.codec import Telemetry
from tiltrotor_sitl.mavlink.wire import Framer

#: moderate values (positions up to 200 km: LocalGeodetic re-anchors) and the exact zeros of both signs
_CLEAN = st.one_of(st.floats(-3e3, 3e3), st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.5]), st.floats(-2e5, 2e5))
#: and also what the packers refuse (a message that fails is skipped on both paths)
_DIRTY = st.one_of(_CLEAN, st.sampled_from([math.nan, math.inf, -math.inf, 1e40]))
_SAFE = st.one_of(st.floats(-3e3, 3e3), st.sampled_from([0.0, -0.0]))


def _v(n, f):
    return st.tuples(*([f] * n))


@st.composite
def _snapshot(draw, t_us: int) -> Snapshot:
    f = draw(st.sampled_from([_CLEAN, _CLEAN, _DIRTY]))
    q = draw(st.one_of(_v(4, st.floats(-1.0, 1.0)), st.just((1.0, 0.0, 0.0, 0.0)), st.just((0.0, 0.0, 0.0, 1.0)),
                       st.just((0.0, 1.0, 0.0, 0.0))))
    measured = Measured(t_us - draw(st.integers(0, 20_000)), draw(_v(3, f)), draw(_v(3, f)),
                        t_us - draw(st.integers(0, 100_000)), draw(_v(3, f)), draw(_v(3, f)), t_us, draw(f), draw(f),
                        draw(f), t_us, draw(_v(3, f)))
    # at rest: every zero of both signs (ODOMETRY's body velocity sums signed zeros)
    velocity = draw(st.one_of(_v(3, f), _v(3, st.sampled_from([0.0, -0.0]))))
    return Snapshot(t_us, draw(_v(3, f)), velocity, q, draw(_v(3, f)), draw(_v(3, f)), draw(_v(4, f)),
                    draw(_v(4, _SAFE)), draw(_v(3, f)), draw(_v(3, f)), draw(f), draw(f), draw(f), draw(st.booleans()),
                    False, draw(st.integers(0, 2 ** 40)), draw(f), draw(st.booleans()), draw(st.booleans()),
                    ExitReason.RUNNING, measured, ())


class _Vehicle:
    """What Telemetry reads from the service's vehicle."""

    def __init__(self, orbit: Orbit | None):
        self.config = SimConfig()
        self.home = Home()
        self.system_id = 1
        self.flight = SimpleNamespace(geofence_enabled=True, geofence_breached=False, orbit_status=orbit)
        self.prearm_ok = True
        self.load_permille = 123
        self.errors_comm = 4
        self.mission_seq, self.mission_total, self.mission_state = 1, 3, 2
        self.reported: list[str] = []

    def report_exception(self, what: str, exc: Exception) -> None:
        self.reported.append(what)


def _same_but_nan_signs(msgid: int, got: list[bytes], expected: list[bytes]) -> bool:
    """Equal but for the sign bit of NaNs, which the replaced NumPy matrix product (ODOMETRY's body
    velocity) set by its memory alignment, not by the values.  A snapshot never holds a NaN (the
    core stops at a non-finite state), so this only widens the comparison for the random inputs."""
    unpack = mav.mavlink_map[msgid].unpacker.unpack
    size = mav.mavlink_map[msgid].unpacker.size

    def key(payload: bytes) -> tuple:
        return tuple("nan" if v != v else (v, math.copysign(1.0, v)) if isinstance(v, float) else v
                     for v in unpack(payload + bytes(size - len(payload))))
    return [len(p) for p in got] == [len(p) for p in expected] and [key(p) for p in got] == [key(p) for p in expected]


def _bits(d: dict) -> dict:
    return {k: struct.pack("<d", v) if isinstance(v, float) else v for k, v in d.items()}


_ORBIT = Orbit((30.0, -40.0), 500.0, -12.0, 3.0, OrbitYaw.FRONT_TANGENT, 0.0)


@settings(max_examples=120, deadline=None)
@given(st.data())
def test_every_payload_equals_the_reference_path(data):
    orbit = data.draw(st.sampled_from([None, _ORBIT]))
    new_v, ref_v = _Vehicle(orbit), _Vehicle(orbit)
    new, ref = Telemetry(new_v, LocalGeodetic(Home()), 1_700_000_000_000_000), \
        ReferenceTelemetry(ref_v, LocalGeodetic(Home()), 1_700_000_000_000_000)
    assert new.streamable == ref.streamable
    ids = sorted(ref.builders)
    t_us = data.draw(st.integers(0, 2 ** 33))
    for _ in range(data.draw(st.integers(1, 5))):
        t_us += data.draw(st.integers(0, 50_000))
        snap = data.draw(_snapshot(t_us))
        status = SimpleNamespace(mode=data.draw(st.sampled_from(["AUTO.LOITER", "AUTO.MISSION", "OFFBOARD"])),
                                 armed=snap.armed, failsafe=data.draw(st.sampled_from(["", "x"])),
                                 landed_state=data.draw(st.sampled_from(["IN_AIR", "ON_GROUND", "?"])))
        new.begin(snap, status)
        ref.begin(snap, status)
        # the order the messages are built in is part of the bytes (LocalGeodetic re-anchors)
        order = data.draw(st.permutations(ids))[:data.draw(st.integers(1, len(ids)))]
        for msgid in order:
            got, expected = new.payloads(msgid), ref.payloads(msgid)
            assert got == expected or _same_but_nan_signs(msgid, got, expected), mav.mavlink_map[msgid].msgname
        assert new.payloads(order[0]) is new.current[order[0]]  # built once per iteration
        assert _bits(new.battery.__dict__) == _bits(ref.battery.__dict__)
    assert new_v.reported == ref_v.reported


@given(st.floats(allow_nan=True, allow_infinity=True), st.integers(-40000, 40000), st.integers(0, 40000))
def test_clamp_is_int_of_max_min(v, lo, span):
    hi = lo + span
    expected = 0 if v != v else int(max(lo, min(hi, v)))
    got = codec._clamp_i(v, lo, hi)
    assert got == expected and type(got) is int


def test_frame_each_frames_as_frame_does_signed_or_not():
    rng = random.Random(5)
    payloads = {m: [bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 60))) for _ in range(rng.randint(0, 3))]
                for m in sorted(codec.P)}
    due = [m for m in payloads for _ in range(rng.randint(1, 2))]
    for sign in (None, lambda frame: bytes(13)):
        one, each = Framer(3, 1), Framer(3, 1)
        one.seq = each.seq = 250  # the sequence number wraps inside the batch
        one.sign = each.sign = sign
        expected = [one.frame(m, codec.P[m].crc_extra, p) for m in due for p in payloads[m]]
        out: list[bytes] = []
        each.frame_each(due, payloads, out)
        assert out == expected and each.seq == one.seq
        assert all(mav.MAVLink(None).decode(bytearray(f)) is not None for f in out[:5] if sign is None)
