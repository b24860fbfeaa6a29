"""A pilot thread for the hardening tests: it owns one pymavlink client, keeps an OFFBOARD
position setpoint streaming at 20 Hz of *simulation* time, and records how far the vehicle is
from it, while the test's main thread throws things at the vehicle.

Only the pilot thread touches the client's connection; the main thread talks to it through
``pilot.call(fn)`` (fn(client) runs in the pilot thread; its result or exception comes back).
The pilot is not a second client: it hooks into the one ``Client`` (its ``tick`` sends the
setpoints before every receive, so they keep going while a call waits for an answer; a
listener records the track).  The client's streamer process repeats the last setpoint every
20 ms of wall time, so a pilot thread starved of CPU on a loaded machine does not starve the
stream (support/setpoint_streamer.py: the harness rule).
"""

from __future__ import annotations

import math
import queue
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass

from pymavlink import mavutil

M = mavutil.mavlink
SETPOINT_PERIOD_MS = 50
HOME_ALT_M = 488.0  # the embedded default home's altitude (AMSL), see support.mavlink_client users


@dataclass(frozen=True)
class Track:
    """What the pilot saw over a window of simulation time."""

    samples: int
    max_error_m: float
    t0_ms: int
    t1_ms: int
    modes: frozenset

    def __str__(self) -> str:
        return (f"{self.samples} samples over {(self.t1_ms - self.t0_ms) / 1000:.1f} s sim, "
                f"max error {self.max_error_m * 100:.2f} cm, modes {sorted(self.modes)}")


def arm_and_takeoff(c, alt_m: float = 3.0, timeout: float = 40.0) -> None:
    # back to back: the take-off follows the arming at once in vehicle time, whatever this
    # client's lag (else COM_DISARM_PRFLT may disarm a vehicle the client is slow to command)
    arm, takeoff = c.commands((M.MAV_CMD_COMPONENT_ARM_DISARM, 1),
                              (M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME_ALT_M + alt_m))
    assert arm.result == M.MAV_RESULT_ACCEPTED, (arm, c.texts[-5:])
    assert takeoff.result == M.MAV_RESULT_ACCEPTED, (takeoff, c.texts[-5:])
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and c.mode() == "LOITER" and c.armed()
           and "LOCAL_POSITION_NED" in c.last and abs(c.last["LOCAL_POSITION_NED"].z + alt_m) < 0.05, timeout,
           "takeoff complete, holding")


def enter_offboard(c, target_ned) -> int:
    """Stream the setpoint for 0.5 s of simulation time, then switch (PX4's rule); from the
    first setpoint on, the client's streamer process keeps the stream alive while this
    thread waits (support/setpoint_streamer.py).  Returns the number of setpoints this
    thread sent (the streamer counts its own: ``Client.stop_streaming``)."""
    n, e, d = target_ned
    c.stream_setpoints()
    until = c.t_ms + 500
    next_sp = c.t_ms
    sent = 0
    while c.t_ms < until:
        if c.t_ms >= next_sp:
            c.send_position_target(n, e, d)
            sent += 1
            next_sp += SETPOINT_PERIOD_MS
        c.recv(0.2)
    c.send_position_target(n, e, d)
    ack = c.set_mode("OFFBOARD")
    assert ack.result == M.MAV_RESULT_ACCEPTED, ack
    return sent + 1


class Pilot(threading.Thread):
    def __init__(self, client, target_ned):
        super().__init__(name="pilot", daemon=True)
        self.c = client
        self.target = tuple(target_ned)
        self.streaming = True
        self._calls: queue.Queue = queue.Queue()
        self._halt = threading.Event()
        self._lock = threading.Lock()
        self._errors: list[tuple[int, float]] = []  # (t_ms, |position - target|)
        self._modes: list[tuple[int, str]] = []
        self._next_sp = 0
        #: setpoints this pilot sent (the tlog must hold every one of them); after stop(), with
        #: those its streamer process repeated
        self.sent = 0
        self.exception: BaseException | None = None

    # -- main-thread API -------------------------------------------------------------------
    def call(self, fn, timeout: float = 30.0):
        fut: Future = Future()
        self._calls.put((fn, fut))
        return fut.result(timeout)

    def move_to(self, target_ned) -> None:
        self.target = tuple(target_ned)

    @property
    def streaming(self) -> bool:
        return self._streaming

    @streaming.setter
    def streaming(self, on: bool) -> None:
        """Off: no setpoints at all (the streamer pauses too); on: from the next tick."""
        self._streaming = on
        if not on and self.c.streamer is not None:
            self.c.streamer.set(None)

    def mark(self) -> int:
        """The vehicle's simulation time as the pilot last saw it."""
        return self.c.t_ms

    def track(self, since_ms: int, until_ms: int | None = None) -> Track:
        with self._lock:
            errs = [e for t, e in self._errors if t >= since_ms and (until_ms is None or t <= until_ms)]
            ts = [t for t, _ in self._errors if t >= since_ms and (until_ms is None or t <= until_ms)]
            modes = frozenset(m for t, m in self._modes if t >= since_ms and (until_ms is None or t <= until_ms))
        return Track(len(errs), max(errs) if errs else math.inf, min(ts) if ts else since_ms,
                     max(ts) if ts else since_ms, modes)

    def wait_sim(self, t_ms: int, timeout: float = 60.0) -> None:
        end = time.time() + timeout
        while self.c.t_ms < t_ms:
            if self.exception is not None:
                raise AssertionError("pilot thread failed") from self.exception
            if time.time() > end:
                raise AssertionError(f"simulation time did not reach {t_ms} ms (at {self.c.t_ms})")
            time.sleep(0.01)

    def settle(self, sim_s: float, timeout: float = 60.0) -> Track:
        """Let ``sim_s`` seconds of simulation pass and return the track over them."""
        t0 = self.mark()
        self.wait_sim(t0 + int(sim_s * 1000), timeout)
        return self.track(t0)

    def stop(self) -> None:
        self._halt.set()
        self.join(30)
        self.sent += self.c.stop_streaming()

    # -- the thread ------------------------------------------------------------------------
    def run(self) -> None:
        c = self.c
        self._next_sp = c.t_ms
        c.listeners.append(self._note)
        c.tick = self._tick
        c.stream_setpoints()  # the stream outlives this thread's hiccups (module doc)
        try:
            while not self._halt.is_set():
                try:
                    fn, fut = self._calls.get_nowait()
                except queue.Empty:
                    pass
                else:
                    try:
                        fut.set_result(fn(c))
                    except BaseException as exc:  # handed back to the caller
                        fut.set_exception(exc)
                c.recv(0.05)  # ticks and notes (the hooks above)
        except BaseException as exc:
            self.exception = exc
        finally:
            c.tick = None
            c.listeners.remove(self._note)

    def _tick(self) -> None:
        c = self.c
        if self.streaming and c.t_ms >= self._next_sp:
            n, e, d = self.target
            c.send_position_target(n, e, d)
            self.sent += 1
            # catch up without a burst if the client fell behind the vehicle clock
            self._next_sp = max(self._next_sp + SETPOINT_PERIOD_MS, c.t_ms)

    def _note(self, m) -> None:
        t = m.get_type()
        if t == "LOCAL_POSITION_NED":
            n, e, d = self.target
            err = math.sqrt((m.x - n) ** 2 + (m.y - e) ** 2 + (m.z - d) ** 2)
            with self._lock:
                self._errors.append((m.time_boot_ms, err))
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            with self._lock:
                self._modes.append((self.c.t_ms, self.c.mode()))


def still_answers(pilot: Pilot, timeout: float = 30.0, resend_s: float = 3.0):
    """REQUEST_MESSAGE(AUTOPILOT_VERSION): the COMMAND_ACK and the message itself.  Sent again
    every ``resend_s`` with the confirmation counting up, as MAVSDK and QGC do: right after a
    flood the vehicle's socket may still be full, and the kernel drops a datagram that finds
    it so (a lost request is UDP's, not the vehicle's; the answer to one that arrives is what
    is checked)."""

    def ask(c):
        got = {}

        def take(m):
            t = m.get_type()
            if t == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE:
                got["ack"] = m
            elif t == "AUTOPILOT_VERSION":
                got["av"] = m
            return "ack" in got and "av" in got

        end = time.monotonic() + timeout
        for confirmation in range(max(1, int(timeout / resend_s))):
            c.mav.command_long_send(c.target, 1, M.MAV_CMD_REQUEST_MESSAGE, confirmation,
                                    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
            try:
                c.wait(take, min(resend_s, max(0.01, end - time.monotonic())), "ACK + AUTOPILOT_VERSION")
                return got["ack"], got["av"]
            except AssertionError:
                if time.monotonic() >= end:
                    raise
        c.wait(take, max(0.01, end - time.monotonic()), "ACK + AUTOPILOT_VERSION")
        return got["ack"], got["av"]

    return pilot.call(ask, timeout + 5)
