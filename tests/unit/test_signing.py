"""MAVLink 2 signing policy, checked with frames that pymavlink itself signs and verifies."""

from __future__ import annotations

import base64
import secrets

import pytest
from pymavlink.dialects.v10 import common as v10
from pymavlink.dialects.v20 import common as mavlink2

from tiltrotor_sitl.mavlink import signing, signing_keys
from tiltrotor_sitl.errors import CliError
from tiltrotor_sitl.mavlink.signing import SigningPolicy, Verdict
from tiltrotor_sitl.mavlink.signing_keys import SigningKeyError

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
NOW_S = 1_760_000_000.0  # a Unix time in 2025
NOW_TICKS = signing.timestamp_from_unix(NOW_S)


def _sender(key: bytes | None = KEY, *, link_id: int = 3, ts: int = NOW_TICKS, sysid: int = 255,
            compid: int = 190):
    """A ground station's pymavlink encoder, set up as mavutil's setup_signing does."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = ts
    return mav


def _arm(mav) -> bytes:
    return mav.command_long_encode(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)


def _heartbeat(mav) -> bytes:
    return mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)


def _radio_status(mav) -> bytes:
    return mav.radio_status_encode(200, 180, 90, 10, 5, 0, 0).pack(mav)


def _policy(key: bytes | None = KEY, allow_setup: bool = False) -> SigningPolicy:
    p = SigningPolicy(key, allow_setup_without_key=allow_setup)
    p.advance_clock(NOW_S)
    return p


# --- keys ------------------------------------------------------------------------------------
def test_key_forms_raw_hex_and_base64():
    assert signing_keys.parse_key(KEY, "t") == KEY
    assert signing_keys.parse_key(KEY.hex().encode() + b"\n", "t") == KEY
    assert signing_keys.parse_key(KEY.hex().upper().encode(), "t") == KEY
    assert signing_keys.parse_key(b"  " + base64.b64encode(KEY) + b"\r\n", "t") == KEY
    # a raw key may hold any byte, newline and NUL included
    raw = b"\n" + bytes(30) + b"\x01"
    assert signing_keys.parse_key(raw, "t") == raw


@pytest.mark.parametrize("data, problem", [
    (b"", "empty"),
    (b"   \n", "empty"),
    (b"ab" * 31, "62 hex digits, expected 64"),
    (b"ab" * 33, "66 hex digits, expected 64"),
    (base64.b64encode(bytes(range(16))), "base64 of 16 bytes, expected 32"),
    (b"correct horse battery staple", "character 8: ' '"),
    (bytes(range(200, 231)), "neither 32 raw bytes nor ASCII"),
    (bytes(32), "all zeros"),
    (b"0" * 64, "all zeros"),
])
def test_bad_keys_are_refused_naming_the_problem(data, problem):
    with pytest.raises(SigningKeyError, match=problem) as exc:
        signing_keys.parse_key(data, "file k.key")
    assert "file k.key" in str(exc.value)
    assert isinstance(exc.value, CliError)  # the CLI prints one line and exits 2
    assert "\n" not in str(exc.value)


def test_load_key_from_file_or_environment(tmp_path):
    f = tmp_path / "vehicle.key"
    f.write_text(KEY.hex() + "\n")
    assert signing_keys.load_key(f, env={}) == KEY
    assert signing_keys.load_key(None, env={signing_keys.KEY_ENV: base64.b64encode(KEY).decode()}) == KEY
    assert signing_keys.load_key(None, env={}) is None
    with pytest.raises(SigningKeyError, match="given twice"):
        signing_keys.load_key(f, env={signing_keys.KEY_ENV: KEY.hex()})
    with pytest.raises(SigningKeyError, match="no such file"):
        signing_keys.load_key(tmp_path / "missing.key", env={})
    with pytest.raises(SigningKeyError, match="is a folder"):
        signing_keys.load_key(tmp_path, env={})
    with pytest.raises(SigningKeyError, match=r"\$TILTROTOR_SIGNING_KEY: 10 hex digits"):
        signing_keys.load_key(None, env={signing_keys.KEY_ENV: "abcdef0123"})


def test_timestamp_units_and_epoch():
    assert signing.timestamp_from_unix(signing.EPOCH_2015_UNIX_S) == 0
    assert signing.timestamp_from_unix(signing.EPOCH_2015_UNIX_S + 1.5) == 150_000
    assert signing.timestamp_from_unix(0) == 0


# --- incoming --------------------------------------------------------------------------------
def test_signed_frames_from_pymavlink_are_accepted_and_counted():
    policy, gcs = _policy(), _sender()
    for _ in range(5):
        assert policy.verify(_arm(gcs)) is Verdict.SIGNED
    assert policy.counters.accepted_signed == 5
    assert policy.counters.dropped == 0
    assert policy.streams[(255, 190, 3)] == gcs.signing.timestamp - 1


def test_without_a_key_everything_passes_uncounted():
    policy = _policy(None)
    assert policy.verify(_arm(_sender(None))) is Verdict.NO_KEY
    assert policy.verify(_arm(_sender())) is Verdict.NO_KEY
    assert policy.counters == signing.SigningCounters()


def test_unsigned_frames_are_dropped_except_heartbeat_and_radio_status():
    policy, plain = _policy(), _sender(None)
    assert policy.verify(_arm(plain)) is Verdict.DROPPED_UNSIGNED
    assert policy.verify(_heartbeat(plain)) is Verdict.UNSIGNED_ALLOWED
    assert policy.verify(_radio_status(plain)) is Verdict.UNSIGNED_ALLOWED
    v1 = v10.MAVLink(None, srcSystem=255, srcComponent=190)
    arm_v1 = v1.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(v1)
    assert arm_v1[0] == 0xFE
    assert policy.verify(arm_v1) is Verdict.DROPPED_UNSIGNED  # MAVLink 1 cannot be signed
    c = policy.counters
    assert (c.dropped_unsigned, c.accepted_unsigned, c.accepted_signed) == (2, 2, 0)


def test_wrong_key_and_tampering_are_bad_signatures():
    policy = _policy()
    assert policy.verify(_arm(_sender(OTHER_KEY))) is Verdict.DROPPED_BAD_SIGNATURE
    good = bytearray(_arm(_sender()))
    # change param1 (arm -> disarm) and fix the CRC, as an attacker without the key can
    tampered = bytearray(good)
    body_end = len(tampered) - 2 - signing.SIGNATURE_BLOCK_LEN
    tampered[10] ^= 0x01
    from pymavlink.generator.mavcrc import x25crc

    crc = x25crc(tampered[1:body_end])
    crc.accumulate(bytes((mavlink2.MAVLink_command_long_message.crc_extra,)))
    tampered[body_end:body_end + 2] = crc.crc.to_bytes(2, "little")
    mavlink2.MAVLink(None).decode(bytearray(tampered[:body_end + 2]) + bytes(13))  # CRC is good
    assert policy.verify(bytes(tampered)) is Verdict.DROPPED_BAD_SIGNATURE
    # a badly signed HEARTBEAT is as good as an unsigned one: allowed
    assert policy.verify(_heartbeat(_sender(OTHER_KEY))) is Verdict.UNSIGNED_ALLOWED
    assert policy.counters.dropped_bad_signature == 2
    assert policy.streams == {}  # nothing unauthenticated is remembered


def test_replays_are_refused_per_stream():
    policy, gcs = _policy(), _sender(link_id=1)
    first, second = _arm(gcs), _arm(gcs)
    assert policy.verify(first) is Verdict.SIGNED
    assert policy.verify(first) is Verdict.DROPPED_REPLAY  # the same frame again
    assert policy.verify(second) is Verdict.SIGNED
    assert policy.verify(first) is Verdict.DROPPED_REPLAY  # an older one
    # the same timestamps on another link id are another stream (spec: sysid, compid, link id)
    other_link = _sender(link_id=2)
    assert policy.verify(_arm(other_link)) is Verdict.SIGNED
    assert policy.counters.dropped_replay == 2


def test_a_new_stream_may_start_at_most_one_minute_behind():
    policy = _policy()
    minute = signing.NEW_STREAM_WINDOW_TICKS
    assert policy.verify(_arm(_sender(link_id=5, ts=NOW_TICKS - minute + 10))) is Verdict.SIGNED
    assert policy.verify(_arm(_sender(link_id=6, ts=NOW_TICKS - minute - 10))) is Verdict.DROPPED_REPLAY


def test_a_forged_future_timestamp_cannot_lock_out_the_real_sender():
    policy, gcs = _policy(), _sender(link_id=1)
    assert policy.verify(_arm(gcs)) is Verdict.SIGNED
    forged = _sender(OTHER_KEY, link_id=1, ts=NOW_TICKS + 10**9)  # same stream, far future
    assert policy.verify(_arm(forged)) is Verdict.DROPPED_BAD_SIGNATURE
    assert policy.verify(_arm(gcs)) is Verdict.SIGNED


def test_accepted_timestamps_move_the_local_clock():
    policy = _policy()
    ahead = NOW_TICKS + 5 * signing.TICKS_PER_S
    policy.verify(_arm(_sender(ts=ahead)))
    assert policy.timestamp == ahead


# --- outgoing --------------------------------------------------------------------------------
def _unsigned_frame_with_flag(mav, msg) -> bytes:
    """A frame packed unsigned, then given the signed flag and a fresh CRC (what a fast framer does)."""
    frame = bytearray(msg.pack(mav))
    frame[2] |= signing.INCOMPAT_FLAG_SIGNED
    from pymavlink.generator.mavcrc import x25crc

    crc = x25crc(frame[1:-2])
    crc.accumulate(bytes((msg.crc_extra,)))
    frame[-2:] = crc.crc.to_bytes(2, "little")
    return bytes(frame)


def test_outgoing_trailer_verifies_in_pymavlink():
    policy = _policy()
    vehicle = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mavlink2.MAVLink(None)
    gcs.signing.secret_key = KEY  # a GCS with the key checks every signature
    stamps = []
    for i in range(3):
        msg = vehicle.heartbeat_encode(2, 12, 0, i, 4)
        frame = _unsigned_frame_with_flag(vehicle, msg)
        signed = frame + policy.trailer(frame, link_id=7)
        decoded = gcs.decode(bytearray(signed))
        assert decoded._signed and decoded._link_id == 7 and decoded.custom_mode == i
        stamps.append(int.from_bytes(signed[-12:-6], "little"))
    assert stamps == sorted(set(stamps)) and stamps[0] > NOW_TICKS
    assert policy.counters.signed_sent == 3
    wrong = mavlink2.MAVLink(None)
    wrong.signing.secret_key = OTHER_KEY
    with pytest.raises(mavlink2.MAVError, match="Invalid signature"):
        wrong.decode(bytearray(signed))
    with pytest.raises(ValueError, match="INCOMPAT_FLAG_SIGNED"):
        policy.trailer(vehicle.heartbeat_encode(2, 12, 0, 0, 4).pack(vehicle))


# --- pymavlink integration --------------------------------------------------------------------
def test_configure_mavlink_applies_the_policy_to_a_pymavlink_link():
    policy = _policy()
    vehicle = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    signing.configure_mavlink(vehicle, policy, link_id=9)
    gcs, plain = _sender(link_id=1), _sender(None)

    assert vehicle.parse_buffer(_arm(gcs))[0].command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
    for frame in (_arm(plain), _arm(_sender(OTHER_KEY))):
        with pytest.raises(mavlink2.MAVError, match="Invalid signature"):
            vehicle.decode(bytearray(frame))
    replay = _arm(gcs)
    vehicle.decode(bytearray(replay))
    with pytest.raises(mavlink2.MAVError, match="Invalid signature"):
        vehicle.decode(bytearray(replay))
    assert vehicle.decode(bytearray(_heartbeat(plain))).get_type() == "HEARTBEAT"
    c = policy.counters
    assert (c.accepted_signed, c.dropped_unsigned, c.dropped_bad_signature, c.dropped_replay,
            c.accepted_unsigned) == (2, 1, 1, 1, 1)

    # what the vehicle sends through pymavlink is signed with the key and its link id
    out = vehicle.heartbeat_encode(2, 12, 0, 0, 4).pack(vehicle)
    checker = mavlink2.MAVLink(None)
    checker.signing.secret_key = KEY
    decoded = checker.decode(bytearray(out))
    assert decoded._signed and decoded._link_id == 9

    # after a key change the link follows; with signing off, everything passes again
    policy.setup_signing(bytes(32), 0, armed=False)
    signing.configure_mavlink(vehicle, policy)
    assert vehicle.decode(bytearray(_arm(plain))).command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
    assert not vehicle.signing.sign_outgoing


# --- SETUP_SIGNING ----------------------------------------------------------------------------
def test_setup_signing_only_while_disarmed():
    policy = _policy(None, allow_setup=True)
    new_key = secrets.token_bytes(32)
    r = policy.setup_signing(list(new_key), NOW_TICKS + 1000, armed=True)
    assert not r.accepted and "armed" in r.text and not policy.enabled
    assert policy.counters.key_changes_refused == 1
    r = policy.setup_signing(list(new_key), NOW_TICKS + 1000, armed=False)
    assert r.accepted and policy.key == new_key and policy.timestamp == NOW_TICKS + 1000
    # a key change while armed is refused, and the old key stays
    r = policy.setup_signing(list(KEY), 0, armed=True)
    assert not r.accepted and policy.key == new_key
    assert policy.verify(_arm(_sender(new_key))) is Verdict.SIGNED


def test_setup_signing_zero_key_turns_signing_off_and_bad_keys_are_refused():
    policy = _policy()
    assert not policy.setup_signing([0] * 32, 5, armed=False).accepted
    assert not policy.setup_signing([1] * 31, 0, armed=False).accepted
    assert policy.enabled and policy.counters.key_changes_refused == 2
    assert not policy.setup_signing([0] * 32, 0, armed=True).accepted  # not while armed either
    r = policy.setup_signing([0] * 32, 0, armed=False)
    assert r.accepted and not policy.enabled
    assert policy.verify(_arm(_sender(None))) is Verdict.NO_KEY


def test_a_new_key_forgets_streams_of_the_old_one():
    policy, gcs = _policy(), _sender(link_id=1)
    policy.verify(_arm(gcs))
    assert policy.streams
    policy.setup_signing(list(OTHER_KEY), 0, armed=False)
    assert policy.streams == {}
    assert policy.verify(_arm(gcs)) is Verdict.DROPPED_BAD_SIGNATURE


def test_setup_signing_message_round_trip():
    """The SETUP_SIGNING message as a GCS sends it carries what setup_signing takes."""
    gcs = _sender()
    msg = mavlink2.MAVLink(None).decode(bytearray(gcs.setup_signing_encode(1, 1, list(OTHER_KEY), 12345).pack(gcs)))
    policy = _policy()
    assert policy.verify(msg.get_msgbuf()) is Verdict.SIGNED
    assert policy.setup_signing(msg.secret_key, msg.initial_timestamp, armed=False).accepted
    assert policy.key == OTHER_KEY


def test_setup_signing_is_logged_with_the_key_zeroed():
    gcs = _sender()
    frame = gcs.setup_signing_encode(1, 1, list(OTHER_KEY), 777).pack(gcs)
    red = signing.redact_setup_signing(frame)
    assert OTHER_KEY not in red and OTHER_KEY in frame
    msg = mavlink2.MAVLink(None).decode(bytearray(red))  # CRC recomputed: log readers parse it
    assert bytes(msg.secret_key) == bytes(32) and msg.initial_timestamp == 777 and msg.target_system == 1
    assert not red[2] & signing.INCOMPAT_FLAG_SIGNED
    other = _arm(gcs)
    assert signing.redact_setup_signing(other) == other
