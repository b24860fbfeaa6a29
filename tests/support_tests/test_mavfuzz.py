"""The fuzz generators make what they claim: checked with pymavlink's own decoder."""

from __future__ import annotations

import math
import socket

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as v10
from pymavlink.dialects.v20 import common as v20

from support import mavfuzz

FUZZ = settings(max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])


def _decoder():
    return v20.MAVLink(None)


def _parse_all(data: bytes) -> tuple[list, int]:
    """Messages pymavlink parses from ``data`` and the number of frames it rejected."""
    mav = _decoder()
    mav.robust_parsing = True  # skip bad frames instead of raising, as a GCS link does
    msgs = [m for m in mav.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
    return msgs, mav.total_receive_errors


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, bytes):
        return a.rstrip(b"\0") == b.rstrip(b"\0")
    return a == b


def test_every_message_of_the_dialect_is_covered():
    classes = mavfuzz.message_classes(v20)
    assert len(classes) == len(v20.mavlink_map) > 200
    assert sum(mavfuzz.v1_capable(c) for c in classes) > 100


@pytest.mark.parametrize("version", [1, 2])
def test_factory_frames_of_every_id_decode_to_the_values_put_in(version):
    factory = mavfuzz.FrameFactory(seed=version)
    checked = 0
    for cls in mavfuzz.message_classes(v20):
        if version == 1 and not mavfuzz.v1_capable(cls):
            continue
        msg = factory.message(cls)
        frame = factory.valid(cls, version).data  # a different draw: only its id is checked here
        assert frame[0] == (0xFE if version == 1 else 0xFD)
        assert _decoder().decode(bytearray(frame)).get_msgId() == cls.id
        # round trip of the values we drew, through pymavlink's encoder and decoder
        enc = mavfuzz.mav_encoder(v10 if version == 1 else v20)
        twin = mavfuzz._v1_twin(msg) if version == 1 else msg
        decoded = _decoder().decode(bytearray(mavfuzz.pack(twin, enc)))
        for name in type(twin).fieldnames:
            assert _same(mavfuzz.field_value(twin, name), mavfuzz.field_value(decoded, name)), (cls.msgname, name)
        checked += 1
    assert checked == (len(v20.mavlink_map) if version == 2 else
                       sum(mavfuzz.v1_capable(c) for c in mavfuzz.message_classes()))


@FUZZ
@given(mavfuzz.valid_frames())
def test_valid_frames_parse(frame):
    msgs, errors = _parse_all(frame.data)
    assert errors == 0
    assert [m.get_msgId() for m in msgs] == [frame.msgid]
    assert msgs[0].get_header().mlen == len(frame.data) - (8 if frame.version == 1 else 12)
    assert (frame.data[0] == 0xFE) == (frame.version == 1)


@FUZZ
@given(mavfuzz.bad_crc_frames())
def test_bad_crc_frames_are_rejected(frame):
    with pytest.raises(Exception, match="CRC"):
        _decoder().decode(bytearray(frame.data))
    msgs, errors = _parse_all(frame.data)
    assert msgs == [] and errors >= 1


@FUZZ
@given(mavfuzz.truncated_frames())
def test_truncated_frames_yield_no_message(data):
    msgs, _ = _parse_all(data)
    assert msgs == []


@FUZZ
@given(mavfuzz.oversized_frames())
def test_oversized_frames_carry_more_than_the_message_and_still_decode(frame):
    cls = v20.mavlink_map[frame.msgid]
    hl = 6 if frame.version == 1 else 10
    assert len(frame.data) - hl - 2 > 0
    assert frame.data[1] == len(frame.data) - hl - 2  # length byte consistent with the bytes
    msg = _decoder().decode(bytearray(frame.data))  # receivers truncate the surplus
    assert msg.get_msgId() == cls.id


@FUZZ
@given(mavfuzz.mixed_datagrams())
def test_mixed_datagrams_do_not_break_the_parser(data):
    _parse_all(data)  # must not raise


def test_v1_and_v2_both_appear_and_targets_can_be_steered():
    seen_versions = set()

    @settings(max_examples=80, deadline=None)
    @given(mavfuzz.valid_frames(ids=[v20.MAVLINK_MSG_ID_COMMAND_LONG, v20.MAVLINK_MSG_ID_SET_MODE],
                                targets=st.just(42)))
    def run(frame):
        seen_versions.add(frame.version)
        assert _decoder().decode(bytearray(frame.data)).target_system == 42

    run()
    assert seen_versions == {1, 2}


def test_factory_is_reproducible_and_covers_every_kind():
    a, b = mavfuzz.FrameFactory(seed=7), mavfuzz.FrameFactory(seed=7)
    seq_a = [a.mixed_datagram() for _ in range(50)]
    assert seq_a == [b.mixed_datagram() for _ in range(50)]
    assert seq_a != [mavfuzz.FrameFactory(seed=8).mixed_datagram() for _ in range(50)]
    f = mavfuzz.FrameFactory(seed=1)
    for _ in range(100):
        bad = f.bad_crc()
        with pytest.raises(Exception, match="CRC"):
            _decoder().decode(bytearray(bad))
        assert _parse_all(f.truncated())[0] == []
        assert _decoder().decode(bytearray(f.oversized())) is not None
    huge = f.huge_datagram()
    assert len(huge) == 65000
    msgs, errors = _parse_all(huge)
    assert msgs and errors  # valid frames are found among the broken ones


def test_v1_frames_of_messages_without_a_v1_form_are_refused():
    f = mavfuzz.FrameFactory()
    with pytest.raises(ValueError, match="MAVLink 1"):
        f.valid(v20.MAVLink_setup_signing_message, version=1)  # id 256


def test_target_override_in_the_factory():
    f = mavfuzz.FrameFactory(seed=3, targets=lambda rng: 1)
    for _ in range(30):
        msg = f.message(v20.MAVLink_command_long_message)
        assert msg.target_system == 1


def test_flood_sends_at_ten_thousand_datagrams_per_second():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        data = [mavfuzz.FrameFactory(seed=i).mixed_datagram(2) for i in range(64)]
        res = mavfuzz.flood(tx, rx.getsockname(), data, rate_hz=10_000, duration_s=0.5)
        got = 0
        while True:
            try:
                rx.recv(65535)
                got += 1
            except BlockingIOError:
                break
    finally:
        rx.close()
        tx.close()
    assert res.sent + res.send_errors == 5000
    # the pacing holds the rate (a loaded machine may only make it slower, never faster)
    assert res.rate_hz <= 10_000 * 1.02
    assert res.elapsed_s < 1.5
    assert got > 0
