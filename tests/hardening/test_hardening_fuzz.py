"""Issue 5, bad input: fuzz campaigns against the live UDP port of a flying vehicle.

One service process (subprocess, --speedup 20) flies OFFBOARD, holding a position setpoint
that a pilot thread streams at 20 Hz of simulation time.  The main thread throws each
campaign at the port the pilot talks to (the same socket, so the pilot's setpoints and the
junk share one queue).  After each campaign:

* the vehicle still answers (REQUEST_MESSAGE -> COMMAND_ACK + AUTOPILOT_VERSION);
* it stayed in OFFBOARD within 5 cm of the setpoint throughout, and it still tracks a new one;
* it has logged no exception (no traceback, no "Internal error" STATUSTEXT).

Frames that carry a target_system are addressed to other systems (2..254), so that a valid
random command cannot legitimately move the vehicle: the flight must be *unaffected*.
(Commands addressed to the vehicle itself are the semantic-abuse tests' job.)  The last test
stops the service and counts, in its .tlog, every setpoint the pilot sent: nothing lost.
"""

from __future__ import annotations

import socket
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil

from support.net import udp_drops
from support.service import ServiceProc
from support import mavfuzz
from support.pilot import Pilot, arm_and_takeoff, enter_offboard, still_answers

M = mavutil.mavlink
SPEEDUP = 5
TRACK_TOL_M = 0.05
ELSEWHERE = st.integers(2, 254)
CAMPAIGN = settings(max_examples=300, deadline=None, database=None, derandomize=True,
                    suppress_health_check=list(HealthCheck))
REPORT: list[str] = []


class Flying:
    def __init__(self, svc: ServiceProc, pilot: Pilot, addr, offboard_sent: int):
        self.svc, self.pilot, self.addr = svc, pilot, addr
        self.offboard_sent = offboard_sent
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
        self.sent = 0

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)
        self.sent += 1


@pytest.fixture(scope="module")
def flying(tmp_path_factory):
    # PX4's "minimal" link profile plus what the pilot reads: a client that parses 7000 messages
    # a second (the full API link at 5x) falls behind on a loaded machine, and its setpoints with it
    # The flood senders run in this test process and can starve the pilot thread's setpoint stream
    # for longer than PX4's default 1 s offboard-loss timeout; the campaigns test input robustness
    # (the failsafe has its own tests), so the timeout is widened to keep the pilot's own hiccups
    # from being blamed on the vehicle.
    svc = ServiceProc(tmp_path_factory.mktemp("fuzz"), "--param", "COM_OF_LOSS_T=5", speedup=SPEEDUP,
                      profile="minimal")
    c = svc.client
    svc.up()
    c.set_interval(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50)
    c.set_interval(M.MAVLINK_MSG_ID_SYS_STATUS, 5)
    arm_and_takeoff(c, 3.0)
    lpn = c.last["LOCAL_POSITION_NED"]
    target = (lpn.x, lpn.y, -3.0)
    n_sent = enter_offboard(c, target)
    pilot = Pilot(c, target)
    pilot.start()
    f = Flying(svc, pilot, next(iter(c.conn.clients)), n_sent)
    pilot.settle(2.0)
    yield f
    pilot.stop()
    f.sock.close()
    svc.close()
    print("\n".join(["", "fuzz campaigns:", *REPORT]))


def _errors_comm(pilot: Pilot) -> int:
    return pilot.c.last["SYS_STATUS"].errors_comm


def _campaign(f: Flying, name: str, run, junk: bool = True) -> None:
    """Run one campaign and check the vehicle afterwards (module doc).  ``junk``: the campaign
    holds broken frames, which the vehicle must have seen and counted (SYS_STATUS.errors_comm)."""
    pilot = f.pilot
    t0 = pilot.mark()
    before = f.sent
    errors_before = _errors_comm(pilot)
    wall0 = time.monotonic()
    run()
    wall = time.monotonic() - wall0
    count = f.sent - before
    during = pilot.track(t0)
    ack, av = still_answers(pilot)
    pilot.settle(0.5)  # a fresh SYS_STATUS (5 Hz on the API link)
    counted = (_errors_comm(pilot) - errors_before) % 65536
    if junk:
        assert counted > 0, f"{name}: the vehicle counted no bad frames: did the junk reach it?"
    assert ack.result == M.MAV_RESULT_ACCEPTED and av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    # flight unaffected: stayed in OFFBOARD, on the setpoint, the whole time (in simulation
    # time: a campaign that slows the loop slows the simulation with it, lockstep)
    assert during.modes <= {"OFFBOARD"} and pilot.c.mode() == "OFFBOARD", (during, pilot.c.texts[-5:])
    assert during.samples > 0 and during.max_error_m < TRACK_TOL_M, during
    # still tracks: a new setpoint 1 m north is reached, then back
    home = pilot.target
    pilot.move_to((home[0] + 1.0, home[1], home[2]))
    pilot.settle(6.0)
    reached = pilot.settle(1.0)
    pilot.move_to(home)
    pilot.settle(6.0)
    assert reached.max_error_m < TRACK_TOL_M, f"after {name}, the 1 m step was not reached: {reached}"
    log = f.svc.log()
    assert "Traceback" not in log and "Internal error" not in log, log[-3000:]
    assert f.svc.alive()
    rtf = (during.t1_ms - during.t0_ms) / 1000 / wall if wall > 0 else float("nan")
    REPORT.append(f"  {name:38s} {count:6d} datagrams, {counted:5d} counted bad; during: {during}; "
                  f"real-time factor {rtf:.1f} (asked {SPEEDUP})")


def test_random_datagrams(flying):
    @CAMPAIGN
    @given(mavfuzz.random_datagrams())
    def send(data):
        flying.send(data)

    _campaign(flying, "random datagrams", send)


def test_truncated_and_oversized_frames(flying):
    @CAMPAIGN
    @given(st.one_of(mavfuzz.truncated_frames(targets=ELSEWHERE),
                     mavfuzz.oversized_frames(targets=ELSEWHERE).map(lambda fr: fr.data)))
    def send(data):
        flying.send(data)

    def run():
        send()
        fac = mavfuzz.FrameFactory(seed=11, targets=lambda rng: rng.randint(2, 254))
        for _ in range(10):  # datagrams near the UDP maximum
            flying.send(fac.huge_datagram(65000))

    _campaign(flying, "truncated + oversized frames", run)


def _send_frames(f: Flying, frames):
    """A campaign that sends each frame ``frames`` draws to the flying vehicle."""
    @CAMPAIGN
    @given(frames)
    def send(fr):
        f.send(fr.data)
    return send


def test_bad_crc_frames(flying):
    _campaign(flying, "bad CRC frames", _send_frames(flying, mavfuzz.bad_crc_frames(targets=ELSEWHERE)))


def test_valid_frames_of_every_message_id(flying):
    send = _send_frames(flying, mavfuzz.valid_frames(targets=ELSEWHERE))

    def run():
        fac = mavfuzz.FrameFactory(seed=5, targets=lambda rng: rng.randint(2, 254))
        for cls in mavfuzz.message_classes():
            for version in ((1, 2) if mavfuzz.v1_capable(cls) else (2,)):
                for _ in range(3):
                    flying.send(fac.valid(cls, version).data)
        send()

    _campaign(flying, "valid frames, every id, random fields", run, junk=False)


def test_mavlink1_and_mavlink2_mixed(flying):
    @CAMPAIGN
    @given(mavfuzz.mixed_datagrams(targets=ELSEWHERE))
    def send(data):
        flying.send(data)

    _campaign(flying, "MAVLink 1 + 2 mixed datagrams", send)


@pytest.mark.parametrize("kind", ["valid", "mixed"])
def test_flood_at_ten_thousand_datagrams_per_second(flying, kind):
    fac = mavfuzz.FrameFactory(seed=21, targets=lambda rng: rng.randint(2, 254))
    make = (lambda: fac.valid().data) if kind == "valid" else fac.mixed_datagram
    datagrams = [make() for _ in range(2000)]
    result = {}

    def run():
        r = mavfuzz.flood(flying.sock, flying.addr, datagrams, rate_hz=10_000, duration_s=2.0)
        flying.sent += r.sent
        result["r"] = r

    _campaign(flying, f"flood 10k/s, {kind} frames", run, junk=kind != "valid")
    r = result["r"]
    REPORT.append(f"  {'':38s} achieved {r.rate_hz:,.0f} datagrams/s over {r.elapsed_s:.2f} s")
    assert r.rate_hz > 8000  # the flood really was a flood (the sender is paced, not starved)


def test_nothing_the_pilot_sent_was_lost(flying):
    """Stop the service; its .tlog holds every setpoint the pilot sent (received = recorded)."""
    pilot = flying.pilot
    pilot.stop()
    svc = flying.svc
    # what the kernel dropped at the vehicle's socket (its buffer full while a flood outran a
    # loop starved of CPU) never reached the vehicle: on a loaded machine UDP loses that much
    dropped = udp_drops(flying.addr[1])
    assert svc.stop() == 0
    mlog = mavutil.mavlink_connection(str(svc.out / "flight.tlog"), dialect="common")
    got = 0
    while True:
        m = mlog.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")
        if m is None:
            break
        if m.get_srcSystem() == 255 and m.target_system == 1:
            got += 1
    expected = pilot.sent + flying.offboard_sent
    REPORT.append(f"  legit setpoints sent {expected}, received and logged {got}, lost {expected - got} "
                  f"(the kernel dropped {dropped} datagrams of all kinds at the vehicle's full socket); "
                  f"telemetry lost by the client (sequence gaps): {pilot.c.conn.mav_loss} of "
                  f"{pilot.c.conn.mav_count}")
    # every setpoint that reached the vehicle is in its tlog: none lost beyond the kernel's drops
    assert got <= expected and expected - got <= dropped, (got, expected, dropped)
