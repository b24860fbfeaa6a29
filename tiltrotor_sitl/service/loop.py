"""The vehicle service: one loop that polls, steps, publishes and paces.

    while running:
        deadline = the earliest of: a telemetry message due on any link, a flight-logic
                   deadline (a trajectory piece, a failsafe timer), a state-table row,
                   the end of --duration, MAX_CHUNK_US from now   (rounded up to a step)
        wait until the deadline is due in wall time (Pacer), or until a socket is readable
          - input: advance to the present, then handle it (its events apply at the next
            control step: setpoint -> control within one physics step)
        advance the simulation to the deadline in one compiled call (sim.advance(n))
        flight.tick -> events for the next advance; a crash -> report, respawn at home
        publish: MAVLink streams due, extra sinks, the run folder (state table); flush logs now and then

Every input handler, sink and the flight logic run under a guard: an exception is
reported (STATUSTEXT ERROR, and the traceback on stderr) and the loop carries on with the
vehicle's last good state.  The core must never raise (the kernel is total: README "Totality"), but if a simulation step
ever does, that flight ends as a crash exactly like a failed run (ExitReason): STATUSTEXT
CRITICAL naming the exception, respawn landed and disarmed at home (``Vehicle.respawn``,
the one crash path).  Whatever else raises inside an iteration is reported and the next
iteration runs: only a signal (or --duration) ends the loop.  SIGINT, SIGTERM, SIGHUP (the
terminal closed) and SIGQUIT (Ctrl-\\) stop the loop at once (a wake-up socket in the
endpoint's selector, see mavlink/links.py) and close everything: links, sinks, the .tlog
and the state table (README "Hardening report", class 12).

Operator messages pass a :class:`~tiltrotor_sitl.service.textlimit.TextLimiter` (repeats collapsed,
a rate limit per severity class) before they become STATUSTEXT and console lines, and the
console itself never blocks the loop (:mod:`tiltrotor_sitl.service.console`).
"""

from __future__ import annotations

import gc
import selectors
import signal
import socket
import time
from typing import Sequence

from . import console as con
from .pacing import Pacer
from .sinks import TelemetrySink
from .vehicle import Vehicle

#: the loop never advances more than this at once (bounds reaction to the wall clock)
MAX_CHUNK_US = 20_000
#: flush the run folder this often (wall seconds)
FLUSH_EVERY_S = 0.25
#: wall pause after the same loop fault repeats (a persistent fault must not spin a core)
LOOP_FAULT_PAUSE_S = 0.01
#: the signals that stop the service cleanly (SIGHUP: the terminal closed; SIGQUIT: Ctrl-\\)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


class Service:
    """The loop (module doc).  ``endpoint`` is the MAVLink endpoint (it owns the sockets)."""

    def __init__(self, vehicle: Vehicle, endpoint, pacer: Pacer, *, recorder=None,
                 extra_sinks: Sequence[TelemetrySink] = (), duration_us: int | None = None):
        self.vehicle = vehicle
        self.endpoint = endpoint
        self.pacer = pacer
        self.recorder = recorder
        self.duration_us = duration_us
        # the run folder's recorder is a sink like the others, last: it closes after every
        # other sink, so the tlog holds what they sent while closing
        vehicle.sinks = [endpoint, *extra_sinks, *([recorder] if recorder is not None else [])]
        self.stop_requested = False
        self.iterations = 0
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        # one selector for every socket the loop waits on (epoll: no fd ceiling); the links
        # register and unregister their own sockets in it as clients come and go
        self.selector: selectors.BaseSelector = endpoint.selector
        self.selector.register(self._wake_r, selectors.EVENT_READ, None)
        self._last_flush = time.monotonic()
        self._busy_since = time.monotonic()
        self._mission_key = None
        #: exceptions the loop itself caught (see _iteration_failed)
        self.loop_faults = 0
        self._deadline_failed = False
        self._fault_key = None
        self._fault_said = 0.0
        self._fault_repeats = 0

    # ---------------------------------------------------------------- signals
    def request_stop(self, *_args) -> None:
        self.stop_requested = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass

    def _install_signals(self):
        old = {}
        for sig in STOP_SIGNALS:
            try:
                old[sig] = signal.signal(sig, self.request_stop)
            except ValueError:  # not the main thread (tests drive the loop from a thread)
                pass
        return old

    # ---------------------------------------------------------------- one step of the loop
    def _deadline(self, t: int, dt: int) -> int:
        v = self.vehicle
        deadline = t + MAX_CHUNK_US  # the earliest of the candidates (module doc), without a list
        d = self.endpoint.next_due_us()
        if d is not None and d < deadline:
            deadline = d
        try:
            d = v.flight.next_deadline(t)
        except Exception as exc:  # a broken timer must not freeze the clock: the loop runs on without it
            d = None
            if not self._deadline_failed:
                self._deadline_failed = True
                v.report_exception("the flight logic's next deadline", exc)
        if d is not None and d < deadline:
            deadline = d
        rec = self.recorder
        if rec is not None and rec.state is not None and rec.state.next_us < deadline:
            deadline = rec.state.next_us
        if self.duration_us is not None and self.duration_us < deadline:
            deadline = self.duration_us
        # round up to a whole step, at least one step ahead
        deadline = -(-deadline // dt) * dt
        return max(deadline, t + dt)

    def _advance_to(self, target_us: int) -> None:
        v = self.vehicle
        sim = v.sim
        n = (target_us - sim.t_us) // sim.dt_us
        if n <= 0:
            return
        if v.events:
            events, v.events = v.events, []
            for ev in events:  # one at a time: a refused event (a SetConfig the core refused) is the only one lost
                try:
                    sim.apply((ev,))
                except Exception as exc:
                    v.report_exception(f"applying {type(ev).__name__} (dropped; the vehicle keeps the old one)", exc)
        t0_us = sim.t_us
        try:
            snap = sim.advance(n)
        except Exception as exc:  # defence in depth: the core must not raise; if it does, the flight crashed
            con.err("The simulation step raised:", exc)
            v.respawn(f"the simulation step at t = {t0_us / 1e6:.3f} s raised {type(exc).__name__}: {exc}")
            snap = v.snapshot
        else:
            v.snapshot = snap
            if snap.exit_reason.failed:
                v.respawn(f"{snap.exit_reason.name}: {snap.exit_reason.value} at t = {snap.t_us / 1e6:.3f} s")
                snap = v.snapshot
        t = snap.t_us
        try:
            v.flight.tick(t, snap)
        except Exception as exc:
            v.report_exception("the flight logic", exc)
        self._drain_flight()
        crash = v.flight.take_crash()  # a hard touchdown (land_detector.crash_reason): the one crash path
        if crash:
            v.respawn(f"{crash} at t = {t / 1e6:.3f} s")
            snap = v.snapshot
        v.tick_texts(t)
        self._publish(snap)

    def _drain_flight(self) -> None:
        try:
            self._drain_flight_unguarded()
        except Exception as exc:
            self.vehicle.report_exception("the flight logic's output", exc)

    def _drain_flight_unguarded(self) -> None:
        v = self.vehicle
        fl = v.flight
        if fl.has_output():  # most iterations have nothing to drain
            events, texts, reached = fl.drain()
            v.events.extend(events)
            for sev, text in texts:
                v.say(sev, text)
            for seq in reached:
                self.endpoint.mission_item_reached(seq)
        key = (v.mission_seq, v.mission_total, v.mission_state, fl.mode == "AUTO.MISSION")
        if key != self._mission_key or fl.mission_changed:
            fl.mission_changed = False
            self._mission_key = key
            self.endpoint.mission_current_changed()

    def _publish(self, snap) -> None:
        v = self.vehicle
        status = v.status()
        v.errors_comm = self.endpoint.errors_comm
        for sink in v.sinks:
            try:
                sink.publish(snap, status)
            except Exception as exc:
                v.report_exception(f"sink {type(sink).__name__}", exc)

    def _handle_input(self, readable, wall: float) -> None:
        v = self.vehicle
        socks = [s for s in readable if s is not self._wake_r]
        if len(socks) != len(readable):
            try:
                self._wake_r.recv(64)
            except OSError:
                pass
        if not socks:
            return
        try:
            self.endpoint.poll(socks, v.sim.t_us, wall)
        except Exception as exc:
            v.report_exception("MAVLink input", exc)
        self._drain_flight()
        try:
            self.endpoint.flush()
        except Exception as exc:
            v.report_exception("MAVLink output", exc)

    # ---------------------------------------------------------------- run
    def run(self) -> int:
        v = self.vehicle
        dt = v.sim.dt_us
        old = self._install_signals()
        pacer = self.pacer
        pacer.start(v.sim.t_us)
        selector = self.selector
        waited = 0.0
        load_t0 = self.wall_start = time.monotonic()
        self.sim_start_us = v.sim.t_us
        # Everything start-up made (numba, numpy, zenoh, pymavlink: ~10^5 objects) is kept for
        # the whole run: out of the cyclic collector's reach, a full collection walks only what
        # the loop allocates (one took 60 ms, 3.5 % of a 40 s window at --speedup 1, issue 14).
        gc.freeze()
        try:
            self._publish(v.snapshot)  # the first HEARTBEAT goes out at t = 0
            while not self.stop_requested:
                try:
                    sim = v.sim  # a respawn may replace it
                    t = sim.t_us
                    if self.duration_us is not None and t >= self.duration_us:
                        break
                    deadline = self._deadline(t, dt)
                    w0 = time.monotonic()
                    readable = pacer.wait(deadline, selector)
                    wall = time.monotonic()
                    waited += wall - w0
                    if readable:
                        if pacer.speedup is not None:
                            present = min(deadline, int(pacer.sim_now_us()) // dt * dt)
                            if present > sim.t_us:
                                self._advance_to(present)
                        self._handle_input(readable, wall)
                        if pacer.speedup is not None and v.sim.t_us < deadline:
                            continue  # not yet due: wait again for the rest of the chunk
                    self._advance_to(deadline)
                    self.iterations += 1
                    if wall - self._last_flush >= FLUSH_EVERY_S:
                        self._last_flush = wall
                        span = wall - load_t0
                        if span > 0:
                            v.load_permille = int(max(0.0, min(1.0, 1.0 - waited / span)) * 1000)
                        waited, load_t0 = 0.0, wall
                        if self.recorder is not None:
                            self.recorder.flush()
                except Exception as exc:  # nothing but a signal or --duration ends the loop
                    self._iteration_failed(exc)
        finally:
            self.wall_end = time.monotonic()
            self.close()
            for sig, handler in old.items():
                signal.signal(sig, handler)
        return 0

    def _iteration_failed(self, exc: Exception) -> None:
        """An exception no inner guard caught: report it (the same one at most once a wall
        second, counted), and pause briefly when it repeats so a persistent fault cannot spin
        a core; the next iteration then runs as usual."""
        key = (type(exc).__name__, str(exc))
        now = time.monotonic()
        self.loop_faults += 1
        if key != self._fault_key or now - self._fault_said >= 1.0:
            repeats = f" (x{self._fault_repeats + 1})" if key == self._fault_key and self._fault_repeats else ""
            self.vehicle.report_exception(f"the service loop{repeats}", exc)
            self._fault_said = now
            self._fault_repeats = 0
        else:
            self._fault_repeats += 1
            time.sleep(LOOP_FAULT_PAUSE_S)
        self._fault_key = key

    def close(self) -> None:
        v = self.vehicle
        try:
            self.selector.unregister(self._wake_r)  # before the endpoint closes the selector
        except (KeyError, ValueError):
            pass
        for sink in v.sinks:
            try:
                sink.close()
            except Exception as exc:
                con.err(f"closing {type(sink).__name__} failed: {exc}")
        for s in (self._wake_r, self._wake_w):
            s.close()
