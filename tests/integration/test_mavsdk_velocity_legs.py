"""The stock MAVSDK-Python offboard velocity examples, flown against the real service.

``examples/offboard_velocity_ned.py`` ("Go West 2 m/s, turn to face East" killed the service:
ZeroDivisionError at kernel.py ``hx / mu``) and ``examples/offboard_velocity_body.py``, one
after the other in one flight.  This re-implements their flow in pymavlink over a real UDP
socket on 127.0.0.1, because MAVSDK is added to the test extras by a later issue; the
setpoint values, frames, type masks and leg durations are the examples' (durations in the
vehicle's simulation time, so the flight is the same at any speed-up):

* VelocityNedYaw -> SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_LOCAL_NED, velocity + yaw
  (position, acceleration and yaw rate ignored: type_mask 0x9C7), yaw in radians;
* VelocityBodyYawspeed -> MAV_FRAME_BODY_NED, velocity + yaw rate (yaw ignored: 0x5C7);
* MAVSDK re-sends the current setpoint at 20 Hz: so does the client here, in simulation
  time, from the message pump (every received message gives the vehicle's clock; a setpoint
  goes out whenever 50 ms of it have passed), so waits for an ACK keep the stream alive;
* ``offboard.stop()`` is a switch to HOLD (AUTO.LOITER).

The vehicle flies every leg without a crash (no CRITICAL STATUSTEXT, no respawn, no
failsafe), the moving legs reach their speed and the West leg turns 180 degrees to face
East, and the service is alive and answering at the end.  COM_OF_LOSS_T stays at its
default; the speed-up is one a loaded 2-core machine sustains.
"""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from support.service import ServiceProc

M = mavutil.mavlink
#: a speed-up a loaded 2-core machine sustains for a Python client streaming 20 Hz of vehicle time:
#: at 4x a starved client once let the default 1 s COM_OF_LOSS_T (250 ms of wall time) expire
SPEEDUP = 2
NED_MASK = 0b1001_1100_0111  # ignore x y z, ax ay az, yaw rate (MAVSDK send_velocity_ned)
BODY_MASK = 0b0101_1100_0111  # ignore x y z, ax ay az, yaw (MAVSDK send_velocity_body)
SETPOINT_PERIOD_MS = 50  # MAVSDK's 20 Hz resend

#: offboard_velocity_ned.py: (what it prints, (north, east, down) m/s, yaw deg, seconds)
NED_LEGS = (
    ("Go up 2 m/s", (0.0, 0.0, -2.0), 0.0, 4),
    ("Go North 2 m/s, turn to face East", (2.0, 0.0, 0.0), 90.0, 4),
    ("Go South 2 m/s, turn to face West", (-2.0, 0.0, 0.0), 270.0, 4),
    ("Go West 2 m/s, turn to face East", (0.0, -2.0, 0.0), 90.0, 4),
    ("Go East 2 m/s", (0.0, 2.0, 0.0), 90.0, 4),
    ("Turn to face South", (0.0, 0.0, 0.0), 180.0, 2),
    ("Go down 1 m/s, turn to face North", (0.0, 0.0, 1.0), 0.0, 4),
)
#: offboard_velocity_body.py: (what it prints, (forward, right, down) m/s, yaw speed deg/s, seconds)
BODY_LEGS = (
    ("Turn clock-wise and climb", (0.0, 0.0, -1.0), 60.0, 5),
    ("Turn back anti-clockwise", (0.0, 0.0, 0.0), -60.0, 5),
    ("Wait for a bit", (0.0, 0.0, 0.0), 0.0, 2),
    ("Fly a circle", (5.0, 0.0, 0.0), 30.0, 15),
    ("Wait for a bit", (0.0, 0.0, 0.0), 0.0, 5),
    ("Fly a circle sideways", (0.0, -5.0, 0.0), 30.0, 15),
    ("Wait for a bit", (0.0, 0.0, 0.0), 0.0, 8),
)


class Offboard:
    """MAVSDK's offboard plugin in miniature: the current setpoint, re-sent every 50 ms of the
    vehicle's clock by a listener on every received message."""

    def __init__(self, client):
        self.c = client
        self.setpoint = None
        self._next_ms = 0
        self.sent = 0
        client.listeners.append(self._on_message)

    def set_velocity_ned(self, vel_ned, yaw_deg: float) -> None:
        self.setpoint = (M.MAV_FRAME_LOCAL_NED, NED_MASK, vel_ned, math.radians(yaw_deg), 0.0)
        self._send()

    def set_velocity_body(self, vel_frd, yawspeed_deg_s: float) -> None:
        self.setpoint = (M.MAV_FRAME_BODY_NED, BODY_MASK, vel_frd, 0.0, math.radians(yawspeed_deg_s))
        self._send()

    def _send(self) -> None:
        frame, mask, (vx, vy, vz), yaw, rate = self.setpoint
        # stamped with the vehicle's clock, as this project's scripts do (flight.py: _setpoint_anchor_us)
        self.c.mav.set_position_target_local_ned_send(self.c.t_ms, 1, 1, frame, mask, 0, 0, 0, vx, vy, vz,
                                                      0, 0, 0, yaw, rate)
        self.sent += 1
        self._next_ms = self.c.t_ms + SETPOINT_PERIOD_MS

    def _on_message(self, m) -> None:
        if self.setpoint is not None and self.c.t_ms >= self._next_ms:
            self._send()


def wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@pytest.fixture()
def vehicle(tmp_path):
    svc = ServiceProc(tmp_path, speedup=SPEEDUP, profile="minimal")
    c = svc.client
    try:
        svc.up()
        for msgid, hz in ((M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20), (M.MAVLINK_MSG_ID_ATTITUDE, 20),
                          (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2), (M.MAVLINK_MSG_ID_HEARTBEAT, 2)):
            c.set_interval(msgid, hz)
        yield svc
    finally:
        svc.close()


def fly_legs(c, legs, send, log) -> None:
    """Each leg: set the setpoint, then let its duration pass in simulation time, recording
    (t_ms, LOCAL_POSITION_NED, ATTITUDE) as they come."""
    for name, vel, yaw, seconds in legs:
        send(vel, yaw)
        t0 = c.t_ms
        samples = []

        def take(m, samples=samples):
            if m.get_type() == "LOCAL_POSITION_NED":
                samples.append((m.time_boot_ms, m, c.last.get("ATTITUDE")))
            return c.t_ms >= t0 + seconds * 1000

        c.wait(take, 60 + 10 * seconds, f"the leg {name!r}")
        log.append((name, vel, yaw, seconds, samples))


def test_mavsdk_offboard_velocity_ned_then_body_legs(vehicle):
    svc = vehicle
    c = svc.client
    ob = Offboard(c)
    # offboard_velocity_ned.py: arm, initial setpoint, start offboard
    ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED, (ack, c.texts[-5:])
    ob.set_velocity_ned((0.0, 0.0, 0.0), 0.0)
    c.wait_sim(c.t_ms + 100)
    assert c.set_mode("OFFBOARD").result == M.MAV_RESULT_ACCEPTED, c.texts[-5:]
    log: list = []
    fly_legs(c, NED_LEGS, ob.set_velocity_ned, log)
    assert c.set_mode("LOITER").result == M.MAV_RESULT_ACCEPTED  # offboard.stop()
    c.wait_sim(c.t_ms + 2000)

    # offboard_velocity_body.py: (already armed) initial setpoint, start offboard
    ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED, ack
    ob.set_velocity_body((0.0, 0.0, 0.0), 0.0)
    c.wait_sim(c.t_ms + 100)
    assert c.set_mode("OFFBOARD").result == M.MAV_RESULT_ACCEPTED, c.texts[-5:]
    fly_legs(c, BODY_LEGS, ob.set_velocity_body, log)
    assert c.set_mode("LOITER").result == M.MAV_RESULT_ACCEPTED
    c.wait_sim(c.t_ms + 1000)

    bad = [(t, sev, text) for t, sev, text in c.texts if sev <= M.MAV_SEVERITY_CRITICAL
           or "failsafe" in text.lower() or "Crash" in text]
    assert not bad, bad
    assert svc.alive() and c.armed() and c.mode() == "LOITER", (c.mode(), c.texts[-8:])
    assert c.last["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_IN_AIR

    by_name = {}
    for name, vel, yaw, seconds, samples in log:
        assert samples, name
        by_name.setdefault(name, (vel, yaw, seconds, samples))
    # the NED legs that move horizontally reach their speed; West then turns to face East
    for name in ("Go North 2 m/s, turn to face East", "Go South 2 m/s, turn to face West",
                 "Go West 2 m/s, turn to face East", "Go East 2 m/s"):
        vel, yaw, seconds, samples = by_name[name]
        t_end = samples[-1][0]
        late = [m for t, m, _ in samples if t >= t_end - 1000]
        vn = sum(m.vx for m in late) / len(late)
        ve = sum(m.vy for m in late) / len(late)
        assert abs(vn - vel[0]) < 0.3 and abs(ve - vel[1]) < 0.3, (name, vn, ve)
        att = samples[-1][2]
        assert abs(wrap_deg(math.degrees(att.yaw) - yaw)) < 10.0, (name, math.degrees(att.yaw))
    _, _, _, west = by_name["Go West 2 m/s, turn to face East"]
    yaw0 = math.degrees(west[0][2].yaw)
    assert abs(wrap_deg(yaw0 - 270.0)) < 10.0, yaw0  # it started facing West: a 180 degree turn
    # the body circle: 5 m/s forward while turning at 30 deg/s
    _, _, _, circle = by_name["Fly a circle"]
    late = [m for t, m, _ in circle if t >= circle[-1][0] - 5000]
    speed = sum(math.hypot(m.vx, m.vy) for m in late) / len(late)
    assert abs(speed - 5.0) < 0.5, speed

    # alive and answering at the end
    c.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    c.wait_type("AUTOPILOT_VERSION", 30)
    assert svc.alive()
    assert svc.stop() == 0
    assert "Traceback" not in svc.log(), svc.log()[-3000:]
