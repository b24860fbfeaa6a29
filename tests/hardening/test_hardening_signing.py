"""Issue 5, security: MAVLink 2 signing and exposure, against the real service.

* A service started with a key file: a client with the key commands it (and verifies what it
  sends); unsigned, wrongly signed and replayed messages other than HEARTBEAT/RADIO_STATUS
  are dropped and counted, exactly; none of them arms, moves or reconfigures the vehicle;
  key changes while armed are refused; SETUP_SIGNING while disarmed changes the key; the
  key never reaches the tlog.
* A service started with the key in $TILTROTOR_SIGNING_KEY signs what it sends.
* A service started without a key takes one from SETUP_SIGNING while disarmed, with
  ``--allow-setup-signing`` (tests/hardening/test_hardening_signing_clock.py: refused without it).
* Bad keys and exposure: refused or warned at start, one line each.
"""

from __future__ import annotations

import base64
import os
import re
import secrets
import socket
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from support.mavlink_client import Client
from support.service import ServiceProc, keyed_service, run_cli
from support.hostile import encoder
from support.net import free_port

M = mavutil.mavlink
#: a speed-up the Python client keeps up with on a loaded machine (the API link: ~430 messages per vehicle s)
SPEEDUP = 10
KEY = secrets.token_bytes(32)
KEY2 = secrets.token_bytes(32)
WRONG = secrets.token_bytes(32)
REPORT: list[str] = []


def _sign(client: Client, key: bytes, link_id: int = 1) -> None:
    """Sign with ``key`` (and verify with it).  mavutil replaces its MAVLink object when the first
    MAVLink 2 frame arrives, dropping the signing set-up: so a message must have arrived first."""
    assert client.conn.WIRE_PROTOCOL_VERSION == "2.0", "receive a MAVLink 2 message before signing"
    client.conn.setup_signing(key, sign_outgoing=True, link_id=link_id)


class Raw:
    """A second ground station: a plain UDP socket with its own pymavlink encoder (any key)."""

    def __init__(self, addr, key: bytes | None = None, link_id: int = 7, sysid: int = 254):
        self.addr = addr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.mav = encoder(sysid, key, link_id)
        self.sent = 0

    def frame(self, msg) -> bytes:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return data

    def send(self, msg) -> bytes:
        data = self.frame(msg)
        self.sock.sendto(data, self.addr)
        self.sent += 1
        return data

    def resend(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)
        self.sent += 1

    def attacks(self) -> list:
        """What an attacker would try: arm, mode, move, reconfigure, re-key, mission, disarm."""
        m = self.mav
        base, main, sub = mavutil.px4_map["OFFBOARD"]
        return [
            m.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0),
            m.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, float("nan"), float("nan"),
                                  float("nan"), 500.0),
            m.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, base, main, sub, 0, 0, 0, 0),
            m.set_mode_encode(1, base, main << 16 | sub << 24),
            m.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                   10, 10, -10, 0, 0, 0, 0, 0, 0, 0, 0),
            m.param_set_encode(1, 1, b"MPC_XY_CRUISE", 3.0, M.MAV_PARAM_TYPE_REAL32),
            m.setup_signing_encode(1, 1, list(WRONG), 0),
            m.mission_count_encode(1, 1, 3, M.MAV_MISSION_TYPE_MISSION),
            m.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_MISSION),
            m.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                  0, 0, 0, 0, 0, 0),
        ]

    def close(self) -> None:
        self.sock.close()


def _answers_to(raw: Raw, window_s: float = 0.6, expect: str | None = None, timeout_s: float = 30.0) -> list[str]:
    """Every message the vehicle sent back to this socket except its streams, over ``window_s``
    of wall time; with ``expect``, first until that answer arrived (bounded by ``timeout_s``: a
    loaded machine may take seconds), then ``window_s`` more for any answer beside it."""
    raw.sock.settimeout(0.05)
    dec = mavlink2.MAVLink(None)
    dec.robust_parsing = True
    got = []
    end = time.time() + (timeout_s if expect is not None else window_s)
    while time.time() < end:
        if expect is not None and expect in got:
            end, expect = time.time() + window_s, None  # it came: listen window_s more
        try:
            data = raw.sock.recv(65535)
        except socket.timeout:
            continue
        for m in dec.parse_buffer(data) or []:
            if m.get_type() in ("COMMAND_ACK", "PARAM_VALUE", "MISSION_REQUEST_INT", "MISSION_ACK",
                                "AUTOPILOT_VERSION"):
                got.append(m.get_type())
    return got


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    svc = keyed_service(tmp_path_factory.mktemp("signing"), KEY, speedup=SPEEDUP)
    _sign(svc.client, KEY)
    svc.expected = {"unsigned": 0, "bad": 0, "replay": 0}
    yield svc
    svc.close()
    print("\n".join(["", "signing:", *REPORT]))


def _sync(c) -> None:
    """Consume everything the vehicle sent before now: a TIMESYNC round trip as a marker."""
    ts1 = secrets.randbelow(1 << 62) + 1
    c.mav.timesync_send(0, ts1)
    c.wait(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == ts1 and m.tc1 != 0, 10, "the TIMESYNC marker")


def _state(c):
    _sync(c)  # so that PARAM_VALUE broadcasts of earlier sets are not mistaken for the answer
    c.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
    pv = c.wait_type("PARAM_VALUE", 5, lambda m: m.param_id == "MPC_XY_CRUISE")
    c.mav.mission_request_list_send(1, 1)
    count = c.wait_type("MISSION_COUNT", 5).count
    c.wait(lambda m: m.get_type() == "HEARTBEAT", 5, "HEARTBEAT")
    return pv.param_value, count, c.mode(), c.armed(), round(c.last["LOCAL_POSITION_NED"].z, 2)


def test_signed_client_commands_and_verifies_the_vehicle(keyed):
    c = keyed.client
    assert "MAVLink signing on (key from file" in keyed.wait_log("MAVLink signing on (key from file")
    hb = c.wait_type("HEARTBEAT", 5)
    assert hb._signed  # pymavlink checked the vehicle's signature with our key
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
    # a mission the attackers will try to clear
    home = c.wait_type("HOME_POSITION", 10)
    c.mav.mission_count_send(1, 1, 1, M.MAV_MISSION_TYPE_MISSION)
    c.wait_type("MISSION_REQUEST_INT", 5)
    c.mav.mission_item_int_send(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                0, 0, 0, float("nan"), home.latitude, home.longitude + 100, 3.0,
                                M.MAV_MISSION_TYPE_MISSION)
    assert c.wait_type("MISSION_ACK", 5).type == M.MAV_MISSION_ACCEPTED
    keyed.before = _state(c)


@pytest.mark.parametrize("who", ["unsigned", "wrong key"])
def test_unsigned_or_wrongly_signed_messages_are_dropped(keyed, who):
    c = keyed.client
    raw = Raw(keyed.addr, key=None if who == "unsigned" else WRONG)
    try:
        for _ in range(3):
            raw.send(raw.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            raw.send(raw.mav.radio_status_encode(200, 180, 90, 10, 5, 0, 0))
        allowed = raw.sent
        for _ in range(5):
            for msg in raw.attacks():
                raw.send(msg)
        answers = _answers_to(raw)
        keyed.expected["unsigned" if who == "unsigned" else "bad"] += raw.sent - allowed
    finally:
        raw.close()
    assert answers == [], answers  # nothing was answered: not even REQUEST_MESSAGE
    assert _state(c) == keyed.before  # not armed, not moved, not reconfigured, mission kept
    REPORT.append(f"  {who}: {allowed} HEARTBEAT/RADIO_STATUS allowed, {raw.sent - allowed} commands/setpoints/"
                  f"params/keys/missions dropped, 0 answered, vehicle unchanged")


def test_replayed_signed_messages_are_refused(keyed):
    c = keyed.client
    raw = Raw(keyed.addr, key=KEY, link_id=9)
    try:
        set4 = raw.send(raw.mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", 4.0, M.MAV_PARAM_TYPE_REAL32))
        assert _answers_to(raw, expect="PARAM_VALUE") == ["PARAM_VALUE"]  # a genuine signed message works
        raw.send(raw.mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", 5.0, M.MAV_PARAM_TYPE_REAL32))
        assert _answers_to(raw, expect="PARAM_VALUE") == ["PARAM_VALUE"]
        replays = 0
        for _ in range(5):  # an eavesdropper replays the first one
            raw.resend(set4)
            replays += 1
        # ... and on another link id, with the same bytes: still the same stream? No: the link id
        # is inside the signed bytes, so it cannot be changed without breaking the signature
        assert _answers_to(raw) == []
        keyed.expected["replay"] += replays
    finally:
        raw.close()
    assert _state(c)[0] == pytest.approx(5.0)
    REPORT.append(f"  replay: {replays} replays of a signed PARAM_SET refused; value kept at the newer 5.0")


def test_key_change_while_armed_is_refused_and_allowed_disarmed(keyed, tmp_path):
    c = keyed.client
    # SETUP_SIGNING right behind the arming (one socket, handled in order): it meets an armed
    # vehicle however far this client lags, before COM_DISARM_PRFLT could disarm it on the ground
    c.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    c.mav.setup_signing_send(1, 1, list(KEY2), 0)
    arm_results = []

    def armed_and_refused(m) -> bool:
        if m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            arm_results.append(m.result)
        return bool(arm_results) and any("SETUP_SIGNING refused: armed" in t for _, _, t in c.texts)

    c.wait(armed_and_refused, 30, "the arming's ACK and the refusal")
    assert arm_results[0] == M.MAV_RESULT_ACCEPTED, arm_results
    # the old key still works
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and not c.armed(), 30, "disarmed")
    c.mav.setup_signing_send(1, 1, list(KEY2), 0)
    # the vehicle now signs with KEY2 (its answer too): a client still on KEY would refuse it
    _sign(c, KEY2, link_id=2)
    hb = c.wait_type("HEARTBEAT", 5)
    assert hb._signed
    assert "Signing key set by SETUP_SIGNING" in keyed.wait_log("Signing key set by SETUP_SIGNING")
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
    # the old key is now a wrong key
    old = Raw(keyed.addr, key=KEY, link_id=3)
    try:
        old.send(old.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        assert _answers_to(old) == []
        keyed.expected["bad"] += 1
    finally:
        old.close()
    assert not c.armed()
    REPORT.append("  key change: refused while armed (old key kept), accepted disarmed; old key then refused")


def test_counters_are_exact_and_the_key_never_reaches_the_tlog(keyed):
    c = keyed.client
    exp = keyed.expected
    # the periodic report (at most every 5 s of simulation time)
    c.wait_sim(c.t_ms + 6000)
    texts = [t for _, _, t in c.texts if t.startswith("Signing: dropped")]
    assert texts, c.texts[-5:]
    assert keyed.stop() == 0
    log = keyed.log()
    line = next(l for l in log.splitlines() if l.startswith("tiltrotor-sitl: signing:"))
    got = dict(unsigned=int(re.search(r"dropped (\d+) unsigned", line)[1]),
               bad=int(re.search(r"(\d+) badly signed", line)[1]),
               replay=int(re.search(r"(\d+) replayed", line)[1]))
    assert got == exp, (line, exp)
    assert re.search(r"1 key changes, 1 refused", line), line
    tlog = (keyed.out / "flight.tlog").read_bytes()
    for k in (KEY, KEY2):
        assert k not in tlog
    mlog = mavutil.mavlink_connection(str(keyed.out / "flight.tlog"), dialect="common")
    setups = []
    while (m := mlog.recv_match(type="SETUP_SIGNING")) is not None:
        setups.append(m)
    assert len(setups) == 2 and all(bytes(m.secret_key) == bytes(32) for m in setups)  # logged, key zeroed
    REPORT.append(f"  counters at shutdown: {line.split('signing: ')[1]}; expected {exp}; key absent from the "
                  f"tlog, both SETUP_SIGNING logged with the key zeroed")


def test_key_from_the_environment_signs_everything_sent(tmp_path):
    client = Client()
    old = os.environ.get("TILTROTOR_SIGNING_KEY")
    os.environ["TILTROTOR_SIGNING_KEY"] = base64.b64encode(KEY).decode()
    try:
        svc = ServiceProc(tmp_path, speedup=SPEEDUP, client=client)
    finally:
        if old is None:
            del os.environ["TILTROTOR_SIGNING_KEY"]
        else:
            os.environ["TILTROTOR_SIGNING_KEY"] = old
    try:
        svc.up()
        _sign(client, KEY)
        signed = [client.wait_type(t, 10)._signed for t in ("HEARTBEAT", "ATTITUDE", "SYS_STATUS")]
        assert all(signed)
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED and ack._signed
        assert "key from $TILTROTOR_SIGNING_KEY" in svc.wait_log("key from $TILTROTOR_SIGNING_KEY")
    finally:
        svc.close()


def test_setup_signing_sets_a_key_on_a_vehicle_started_without_one(tmp_path):
    svc = ServiceProc(tmp_path, "--allow-setup-signing", speedup=SPEEDUP)
    c = svc.client
    try:
        svc.up()
        # the console writes its lines in order: once the warning that follows it is there, a
        # "signing on" line would be too
        assert "MAVLink signing on" not in svc.wait_log("--allow-setup-signing: the first SETUP_SIGNING")
        c.mav.setup_signing_send(0, 1, list(KEY), 0)  # a broadcast is not taken
        c.mav.setup_signing_send(1, 1, list(KEY), 0)
        c.wait(lambda m: m.get_type() == "STATUSTEXT" and "Signing key set" in m.text, 5, "key set")
        addr = next(iter(c.conn.clients))
        raw = Raw(addr)
        try:
            raw.send(raw.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            assert _answers_to(raw) == []
        finally:
            raw.close()
        _sign(c, KEY)
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
        # a zero key turns signing off (disarmed); then the vehicle answers unsigned clients again
        c.mav.setup_signing_send(1, 1, [0] * 32, 0)
        c.conn.disable_signing()
        assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == \
            M.MAV_RESULT_ACCEPTED
        assert "Signing off (SETUP_SIGNING with a zero key)" in svc.wait_log("Signing off (SETUP_SIGNING")
    finally:
        svc.close()
    assert "2 key changes, 0 refused" in svc.log()


# ------------------------------------------------------------------ keys and exposure at start
@pytest.mark.parametrize("content, problem", [
    (b"", "empty"),
    (b"abc123", "6 hex digits, expected 64"),
    (b"\x00" * 32, "all zeros"),
    (b"not a key at all!", "neither 64 hex digits nor valid base64"),
])
def test_bad_key_files_are_refused_at_start(tmp_path, content, problem):
    key = tmp_path / "bad.key"
    key.write_bytes(content)
    r = run_cli("run", "--no-zenoh", "--no-default-links", "--mavlink", "udpin:127.0.0.1:0",
                "--signing-key-file", str(key), "--out", str(tmp_path / "run"), timeout=60)
    assert r.returncode == 2, r
    lines = (r.stdout + r.stderr).strip().splitlines()
    assert len(lines) == 1 and problem in lines[0] and str(key) in lines[0], lines
    assert "Traceback" not in r.stderr


def test_missing_key_file_is_refused(tmp_path):
    r = run_cli("run", "--no-zenoh", "--no-default-links", "--mavlink", "udpin:127.0.0.1:0",
                "--signing-key-file", str(tmp_path / "nope.key"), "--out", str(tmp_path / "run"))
    assert r.returncode == 2 and "no such file" in r.stderr + r.stdout


def test_default_is_loopback_only_and_remote_needs_a_flag(tmp_path):
    port = free_port(socket.SOCK_DGRAM)
    r = run_cli("run", "--no-zenoh", "--no-default-links", "--mavlink", f"udpin:0.0.0.0:{port}",
                "--out", str(tmp_path / "a"), "--duration", "0.1", "--speedup", "max")
    assert r.returncode == 2 and "--allow-remote" in r.stderr + r.stdout
    # the default links are loopback: PX4 SITL's ports on 127.0.0.1
    r = run_cli("run", "--no-zenoh", "--instance", "77", "--out", str(tmp_path / "b"), "--duration", "0.1",
                "--speedup", "max")
    assert r.returncode == 0, r.stderr
    links = [l for l in r.stdout.splitlines() if l.startswith("MAVLink ")]
    assert len(links) == 2 and all("127.0.0.1" in l for l in links), links
    assert "warning" not in r.stdout


def test_remote_exposure_warns_when_signing_is_off(tmp_path):
    keyfile = tmp_path / "k"
    keyfile.write_bytes(KEY)
    outs = {}
    for name, extra in (("off", []), ("on", ["--signing-key-file", str(keyfile)])):
        port = free_port(socket.SOCK_DGRAM)
        r = run_cli("run", "--no-zenoh", "--no-default-links", "--allow-remote", "--mavlink",
                    f"udpin:0.0.0.0:{port}", "--out", str(tmp_path / name), "--duration", "0.1",
                    "--speedup", "max", *extra)
        assert r.returncode == 0, r.stderr
        outs[name] = r.stdout
    warn = [l for l in outs["off"].splitlines() if l.startswith("warning:")]
    assert len(warn) == 1 and "signing is off" in warn[0] and "0.0.0.0" in warn[0], outs["off"]
    assert "warning:" not in outs["on"] and "MAVLink signing on" in outs["on"]
    REPORT.append("  exposure: 0.0.0.0 refused without --allow-remote; with it, one start-up warning when "
                  "signing is off, none when on")
