"""The service survives whatever the core does.

The core must never raise; this is the defence behind that promise.  The service runs in
this process (``cli.main(["run", ...])`` in a thread, real MAVLink sockets and a real Zenoh
session on 127.0.0.1), with one fault injected into the real simulation: while the vehicle
flies, one ``Simulation._run_kernel`` call raises ZeroDivisionError, as the kernel's
``hx / mu`` did for the MAVSDK velocity legs before it was guarded.  That flight must end
as a crash (STATUSTEXT CRITICAL naming the exception), the vehicle respawns landed and
disarmed at home, and every link, the run folder and Zenoh carry on; the vehicle then flies
again.  The real input that used to raise is flown in tests/integration/test_mavsdk_velocity_legs.py.
"""

from __future__ import annotations

import json
import threading
import time

import pytest
import zenoh

from tiltrotor_sitl import cli
from tiltrotor_sitl.service import loop as service
from tiltrotor_sitl.telemetry import zenoh_config as zc
from tiltrotor_sitl.core.sim import Simulation

from support.mavlink_client import Client
from support.pilot import arm_and_takeoff
from support.net import free_port

SPEEDUP = "5"


class Fault:
    """Arms one ZeroDivisionError in the next kernel call of an armed vehicle."""

    def __init__(self) -> None:
        self.armed = threading.Event()
        self.fired_at_us: int | None = None


@pytest.fixture()
def in_process_service(tmp_path, monkeypatch):
    fault = Fault()
    real = Simulation._run_kernel

    def run_kernel(sim, n_steps, log, log_interval_us):
        if sim.armed and fault.armed.is_set():
            fault.armed.clear()
            fault.fired_at_us = sim.t_us
            sim.X[:] = float("nan")  # the kernel died half-way: the state is garbage
            raise ZeroDivisionError("float division by zero (injected by the test)")
        return real(sim, n_steps, log, log_interval_us)

    monkeypatch.setattr(Simulation, "_run_kernel", run_kernel)
    services: list = []
    real_init = service.Service.__init__

    def init(self, *a, **kw):
        real_init(self, *a, **kw)
        services.append(self)

    monkeypatch.setattr(service.Service, "__init__", init)
    client = Client()
    zport = free_port()
    out = tmp_path / "run"
    argv = ["run", "--no-default-links", "--speedup", SPEEDUP, "--mavlink", f"api@udpout:127.0.0.1:{client.port}",
            "--out", str(out), "--zenoh-listen", f"tcp/127.0.0.1:{zport}", "--zenoh-prefix", "survive"]
    result: dict = {}

    def target():
        try:
            result["rc"] = cli.main(argv)
        except BaseException as exc:  # the test reports it
            result["exc"] = exc

    thread = threading.Thread(target=target, name="service", daemon=True)
    thread.start()
    try:
        yield client, fault, out, zport, services, result
    finally:
        end = time.time() + 60
        while not services and thread.is_alive() and time.time() < end:
            time.sleep(0.05)
        for s in services:
            s.request_stop()
        thread.join(30)
        client.close()


def test_a_step_that_raises_is_a_crash_and_the_service_carries_on(in_process_service):
    c, fault, out, zport, services, result = in_process_service
    c.wait_type("HEARTBEAT", 60)
    session = zenoh.open(zc.build_config(mode="client", connect=[f"tcp/127.0.0.1:{zport}"]))
    try:
        states: list[dict] = []
        sub = session.declare_subscriber("survive/1/state",
                                         lambda s: states.append(json.loads(s.payload.to_bytes())))
        arm_and_takeoff(c, alt_m=3.0, timeout=120)
        assert states, "no Zenoh state before the crash"

        tlog, table = out / "flight.tlog", out / "state.csv"
        fault.armed.set()
        crash = c.wait(lambda m: m.get_type() == "STATUSTEXT" and any(
            sev == 2 and "ZeroDivisionError" in text for _, sev, text in c.texts), 60, "the crash STATUSTEXT")
        assert crash is not None and fault.fired_at_us is not None
        text = next(text for _, sev, text in c.texts if sev == 2 and "ZeroDivisionError" in text)
        assert text.startswith("Crash: the simulation step at t = ") and "Respawning landed and disarmed" in text
        t_crash_ms = c.t_ms

        # respawned: disarmed, landed, at home, on the same (still advancing) clock
        c.wait(lambda m: m.get_type() == "HEARTBEAT" and not c.armed(), 30, "disarmed heartbeat")
        c.wait_type("EXTENDED_SYS_STATE", 30, lambda m: m.landed_state == 1)  # MAV_LANDED_STATE_ON_GROUND
        pos = c.wait_type("LOCAL_POSITION_NED", 30, lambda m: m.time_boot_ms > t_crash_ms)
        assert abs(pos.x) < 1e-6 and abs(pos.y) < 1e-6 and abs(pos.z) < 0.01, pos
        assert pos.vx == pos.vy == pos.vz == 0.0

        # every link still answers, the run folder and Zenoh keep growing
        sizes = tlog.stat().st_size, table.stat().st_size
        c.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE(AUTOPILOT_VERSION)
        c.wait_type("AUTOPILOT_VERSION", 30)
        c.wait_sim(c.t_ms + 2000, 60)
        end = time.time() + 30
        # both must grow (a tuple <= compares the tlog alone once it grew; the state table is
        # written once a wall second, recorder.STATE_FLUSH_EVERY)
        while time.time() < end and not (tlog.stat().st_size > sizes[0] and table.stat().st_size > sizes[1]):
            c.recv(0.2)
        assert tlog.stat().st_size > sizes[0] and table.stat().st_size > sizes[1]
        end = time.time() + 30
        while time.time() < end and not any(d["t_us"] > fault.fired_at_us + 1_000_000 for d in states[-50:]):
            time.sleep(0.1)
        assert any(d["t_us"] > fault.fired_at_us + 1_000_000 for d in states[-50:]), "Zenoh stopped"
        assert states[-1]["armed"] is False

        # and it is a working vehicle: it flies again
        arm_and_takeoff(c, alt_m=2.0, timeout=120)
        sub.undeclare()
    finally:
        session.close()
    assert services and services[0].vehicle.crashes == 1 and services[0].loop_faults == 0
    assert "exc" not in result, result


def test_a_fault_anywhere_in_the_loop_is_reported_and_the_clock_runs_on(in_process_service, monkeypatch):
    """No inner guard catches these: a flight-logic timer that always raises, and three loop
    iterations that raise before they advance.  The vehicle's clock keeps running and the
    vehicle still flies; each fault is said once (STATUSTEXT ERROR)."""
    from tiltrotor_sitl.flight.logic import FlightLogic

    c, fault, out, zport, services, result = in_process_service
    c.wait_type("HEARTBEAT", 60)
    real_deadline = service.Service._deadline
    left = [3]

    def deadline(self, t, dt):
        if left[0] > 0:
            left[0] -= 1
            raise RuntimeError("injected loop fault")
        return real_deadline(self, t, dt)

    def broken_timer(self, t_us):
        raise KeyError("injected timer fault")

    monkeypatch.setattr(service.Service, "_deadline", deadline)
    monkeypatch.setattr(FlightLogic, "next_deadline", broken_timer)
    t0 = c.t_ms
    c.wait_sim(t0 + 3000, 60)
    arm_and_takeoff(c, alt_m=2.0, timeout=120)
    texts = [text for _, sev, text in c.texts if sev == 3]
    assert any("service loop" in t and "injected loop fault" in t for t in texts), texts
    assert sum("injected timer fault" in t for t in texts) == 1, texts
    assert left[0] == 0 and services[0].loop_faults == 3 and services[0].vehicle.crashes == 0
