"""``run --count N`` (issue 12 "Fleets"): the real service over real sockets on PX4's port scheme.

A fleet of 3 is instances 0..2: system ids 1..3, each API link sending to 14540+i from local
14580+i (PX4's px4-rc.mavlink).  The test listens where MAVSDK's ``udp://:14540+i`` would, so it
needs those three ports free; every wait is on the vehicles' own clocks (time_boot_ms)."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from support.fleet import Fleet, client_on
from support.mavlink_client import Client
from support.pilot import arm_and_takeoff
from support.service import STARTUP_TIMEOUT_S, run_cli
from tiltrotor_sitl.cli import run as service_cli
from tiltrotor_sitl.core.geodesy import Home, LocalGeodetic

from pymavlink.dialects.v20 import common as M  # noqa: E402  (the dialect the service speaks)

SPACING_M = 7.0


def _landed_and_disarmed(c: Client, since_ms: int) -> None:
    c.wait_sim(since_ms, 60)
    hb = c.wait_type("HEARTBEAT", 30, lambda m: m.get_srcComponent() == 1)
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, c.texts[-5:]
    pos = c.wait_type("LOCAL_POSITION_NED", 30)
    assert abs(pos.z) < 0.1, pos
    ext = c.wait_type("EXTENDED_SYS_STATE", 30)
    assert ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_count_3_on_px4_ports_each_flies_alone(tmp_path):
    clients = [client_on(14540 + i) for i in range(3)]
    fleet = Fleet(tmp_path, "--count", "3", "--spacing", str(SPACING_M), "--no-zenoh", "--state-rate", "10")
    try:
        for i, c in enumerate(clients):
            hb = c.wait_type("HEARTBEAT", STARTUP_TIMEOUT_S, lambda m: m.get_srcComponent() == 1)
            assert hb.get_srcSystem() == i + 1
            assert hb.autopilot == M.MAV_AUTOPILOT_PX4
            assert next(iter(c.conn.clients)) == ("127.0.0.1", 14580 + i)  # PX4's local API port
            c.target = i + 1
        log = fleet.log()
        for i in range(3):
            assert f"udpout -> 127.0.0.1:14550 (local 127.0.0.1:{18570 + i}" in log
        # homes on the grid: vehicle 2 is SPACING_M east of vehicle 1, vehicle 3 SPACING_M north
        fixes = [c.wait_type("GLOBAL_POSITION_INT", 30) for c in clients]
        geo = LocalGeodetic(Home(fixes[0].lat * 1e-7, fixes[0].lon * 1e-7, 488.0))
        e2, n2, _ = geo.geodetic_to_enu(fixes[1].lat * 1e-7, fixes[1].lon * 1e-7, 488.0)
        e3, n3, _ = geo.geodetic_to_enu(fixes[2].lat * 1e-7, fixes[2].lon * 1e-7, 488.0)
        assert math.isclose(e2, SPACING_M, abs_tol=0.05) and abs(n2) < 0.05, (e2, n2)
        assert abs(e3) < 0.05 and math.isclose(n3, SPACING_M, abs_tol=0.05), (e3, n3)
        # vehicle 2 takes off; 1 and 3 stay landed and disarmed
        arm_and_takeoff(clients[1], 3.0)
        t_ms = clients[1].t_ms
        for c in (clients[0], clients[2]):
            _landed_and_disarmed(c, t_ms)
        # then vehicle 3 on its own: vehicle 1 still landed, vehicle 2 still holding at 3 m
        arm_and_takeoff(clients[2], 2.0)
        _landed_and_disarmed(clients[0], clients[2].t_ms)
        clients[1].wait_sim(clients[2].t_ms, 60)
        pos = clients[1].wait_type("LOCAL_POSITION_NED", 30)
        assert abs(pos.z + 3.0) < 0.1, pos
    finally:
        rc = fleet.stop()
        for c in clients:
            c.close()
    assert rc == 0, fleet.log()[-3000:]
    for i in range(3):  # each run folder whole after Ctrl-C
        assert (fleet.out / f"i{i}" / "flight.tlog").stat().st_size > 0
        assert (fleet.out / f"i{i}" / "state.csv").read_text().count("\n") > 10


def test_garbage_to_one_vehicle_leaves_the_others_flying(tmp_path):
    """Nothing in one vehicle stops the others: vehicle 1 gets random bytes and nonsense commands."""
    base = 5  # instances 5, 6: API ports 14545, 14546
    clients = [client_on(14540 + base + i) for i in range(2)]
    fleet = Fleet(tmp_path, "--count", "2", "--instance", str(base), "--no-zenoh", "--state-rate", "0")
    try:
        for i, c in enumerate(clients):
            hb = c.wait_type("HEARTBEAT", STARTUP_TIMEOUT_S, lambda m: m.get_srcComponent() == 1)
            assert hb.get_srcSystem() == base + i + 1
            c.target = base + i + 1
        victim = clients[0]
        rnd = __import__("random").Random(12)
        for _ in range(300):
            victim.conn.write(bytes(rnd.getrandbits(8) for _ in range(rnd.randint(1, 300))))
        ack = victim.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.inf)
        assert ack.result != M.MAV_RESULT_ACCEPTED
        arm_and_takeoff(clients[1], 2.0)
        victim.wait_sim(clients[1].t_ms, 60)  # the victim's clock still runs with the other's
    finally:
        rc = fleet.stop()
        for c in clients:
            c.close()
    assert rc == 0, fleet.log()[-3000:]


@pytest.mark.parametrize("args, words", [
    (["--count", "0"], "--count 0"),
    (["--count", "two"], "--count 'two'"),
    (["--count", "256"], "1..255"),
    (["--instance", "250", "--count", "10"], "<= 254"),
    (["--count", "3", "--spacing", "-5"], "--spacing -5"),
    (["--count", "3", "--spacing", "inf"], "--spacing inf"),
    (["--count", "3", "--spacing", "five"], "--spacing 'five'"),
    (["--count", "2", "--mavlink", "udpin:127.0.0.1:0"], "--mavlink with --count"),
])
def test_bad_count_or_spacing_is_one_line_and_exit_2(tmp_path, args, words):
    r = run_cli("run", "--no-zenoh", "--duration", "1", "--out", str(tmp_path / "o"), *args)
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert r.returncode == 2 and len(lines) == 1 and words in lines[0], (r.returncode, lines)
    assert not (tmp_path / "o").exists()


def test_mavsdk_connects_to_instance_2_of_a_fleet(tmp_path):
    """MAVSDK's ``udpin://:14542`` (PX4's API port of instance 2) finds system id 3 and flies it."""
    from mavsdk import System
    from support.net import free_port

    probe = client_on(14542)  # the port must be free for MAVSDK: take and release it
    probe.close()
    fleet = Fleet(tmp_path, "--count", "3", "--no-zenoh", "--state-rate", "0")

    async def fly() -> tuple[int, float]:
        drone = System(mavsdk_server_address=None, port=free_port())
        await asyncio.wait_for(drone.connect(system_address="udpin://127.0.0.1:14542"), 90)
        server = drone._server_process
        try:
            async def first(stream, pred):
                async for item in stream:
                    if pred(item):
                        return item
            await asyncio.wait_for(first(drone.core.connection_state(), lambda s: s.is_connected), 90)
            await asyncio.wait_for(first(drone.telemetry.health(), lambda h: h.is_armable), 90)
            info = await asyncio.wait_for(drone.info.get_identification(), 30)
            await drone.action.set_takeoff_altitude(2.5)
            await drone.action.arm()
            await drone.action.takeoff()
            pos = await asyncio.wait_for(first(drone.telemetry.position(),
                                               lambda p: p.relative_altitude_m > 2.3), 120)
            return info, pos.relative_altitude_m
        finally:
            drone._stop_mavsdk_server()
            if server is not None:
                server.wait(10)

    try:
        _info, alt = asyncio.run(fly())
        assert alt > 2.3
        # it was vehicle 3 that flew: the log names its sysid, and instance 0's API port got nothing back
        assert "vehicle sysid 3 (instance 2)" in fleet.log()
    finally:
        rc = fleet.stop()
    assert rc == 0, fleet.log()[-3000:]
    log = fleet.log()
    api_lines = {i: next(line for line in log.splitlines() if f"MAVLink api@udpout:127.0.0.1:{14540 + i}:" in line)
                 for i in range(3)}
    assert "0 datagrams in" in api_lines[0] and "0 datagrams in" not in api_lines[2], api_lines
    assert service_cli.api_port(2) == 14542


def test_processes_layout_runs_each_vehicle_in_its_own_process(tmp_path):
    """``--processes``: the same fleet, one ``run`` process per vehicle; --duration ends each, folders whole."""
    r = run_cli("run", "--count", "2", "--processes", "--instance", "40", "--no-zenoh", "--speedup", "5",
                "--duration", "2", "--state-rate", "10", "--out", str(tmp_path / "f"))
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-2000:])
    for i in (40, 41):
        assert f"vehicle sysid {i + 1} (instance {i})" in r.stdout
        assert (tmp_path / "f" / f"i{i}" / "flight.tlog").stat().st_size > 0
    assert r.stdout.count("stopped at t = 2.000 s") == 2, r.stdout[-2000:]


def test_ctrl_c_stops_every_process_of_a_processes_fleet_with_its_run_folder_whole(tmp_path):
    fleet = Fleet(tmp_path, "--count", "2", "--processes", "--instance", "44", "--no-zenoh", "--state-rate", "10")
    try:
        end = time.monotonic() + STARTUP_TIMEOUT_S
        csvs = [fleet.out / f"i{i}" / "state.csv" for i in (44, 45)]
        while not all(p.exists() and p.read_text().count("\n") > 3 for p in csvs):  # both flying, rows written
            assert fleet.proc.poll() is None and time.monotonic() < end, fleet.log()[-3000:]
            time.sleep(0.2)
    finally:
        rc = fleet.stop()
    assert rc == 0, fleet.log()[-3000:]
    log = fleet.log()
    assert log.count("tiltrotor-sitl: stopped at t = ") == 2, log[-3000:]
    for i in (44, 45):
        assert (fleet.out / f"i{i}" / "flight.tlog").stat().st_size > 0
        assert f"run folder {fleet.out / f'i{i}'}" in log
