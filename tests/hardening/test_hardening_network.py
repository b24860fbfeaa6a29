"""Issue 5, faults: lossy networks (through tests/support/udp_proxy.py) and client churn.

The service (subprocess, --speedup 5) sends its API link to the proxy, the proxy to the
client; everything the client sends goes back through the proxy.  The documented behaviour
under loss (docs/mavlink.md "Offboard setpoints", PX4's offboard rules):

* loss, duplication and reordering that leave the setpoint stream alive: OFFBOARD keeps
  tracking, no failsafe;
* the stream gone for COM_OF_LOSS_T (1 s, simulation time): hold (AUTO.LOITER); gone for a
  further COM_FAIL_ACT_T (5 s): land; once the link is back, OFFBOARD is accepted again
  and tracks, and a landed vehicle arms and flies again.
"""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil

from support.mavlink_client import Client
from support.service import ServiceProc
from support.pilot import Pilot, arm_and_takeoff, enter_offboard, still_answers
from support.udp_proxy import TO_CLIENT, TO_SERVICE, UdpProxy

M = mavutil.mavlink
SPEEDUP = 5
TOL_M = 0.05
REPORT: list[str] = []


class Lossy:
    def __init__(self, tmp):
        self.client = Client()
        self.proxy = UdpProxy(client_addr=("127.0.0.1", self.client.port), seed=5).start()
        real_port = self.client.port
        self.client.port = self.proxy.service_port  # the service sends to the proxy
        # the minimal profile plus what the pilot reads (see test_hardening_fuzz)
        self.svc = ServiceProc(tmp, speedup=SPEEDUP, client=self.client, profile="minimal")
        self.client.port = real_port
        c = self.client
        self.svc.up()
        for mid, hz in ((M.MAVLINK_MSG_ID_HEARTBEAT, 20), (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50),
                        (M.MAVLINK_MSG_ID_SYS_STATUS, 5)):
            for _ in range(5):  # through a proxy that may be lossy: ask until acknowledged
                try:
                    c.set_interval(mid, hz)
                    break
                except AssertionError:
                    continue
        arm_and_takeoff(c, 3.0)
        lpn = c.last["LOCAL_POSITION_NED"]
        self.target = (lpn.x, lpn.y, -3.0)
        enter_offboard(c, self.target)
        self.pilot = Pilot(c, self.target)
        self.pilot.start()

    def close(self):
        self.pilot.stop()
        self.svc.close()
        self.proxy.close()


@pytest.fixture(scope="module")
def lossy(tmp_path_factory):
    f = Lossy(tmp_path_factory.mktemp("lossy"))
    yield f
    f.close()
    print("\n".join(["", "lossy network:", *REPORT]))


def _offboard_again(f: Lossy):
    """Back to OFFBOARD (accepted), then 3 s of vehicle time tracked in it; that track."""
    def switch(c):
        ack = c.set_mode("OFFBOARD")
        return ack.result

    assert f.pilot.call(switch) == M.MAV_RESULT_ACCEPTED
    resumed = f.pilot.settle(3.0)
    assert f.pilot.c.mode() == "OFFBOARD" and resumed.max_error_m < TOL_M, resumed
    return resumed


def test_loss_duplication_reordering_keep_offboard_tracking(lossy):
    p, proxy = lossy.pilot, lossy.proxy
    imp = dict(loss=0.2, duplicate=0.05, reorder=0.1)
    for d in (TO_SERVICE, TO_CLIENT):
        proxy.set(d, **imp)
    before = proxy.stats()
    track = p.settle(30.0)
    after = proxy.stats()
    for d in (TO_SERVICE, TO_CLIENT):
        proxy.set(d, loss=0.0, duplicate=0.0, reorder=0.0)
    c_up = {k: getattr(after[TO_SERVICE], k) - getattr(before[TO_SERVICE], k)
            for k in ("received", "dropped", "duplicated", "reordered")}
    assert c_up["dropped"] > 0 and c_up["duplicated"] > 0 and c_up["reordered"] > 0
    assert track.modes == {"OFFBOARD"}, (track, p.c.texts[-3:])
    assert track.max_error_m < TOL_M, track
    ack, _ = still_answers(p)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    REPORT.append(f"  20% loss, 5% dup, 10% reorder both ways, 30 s sim: client->vehicle {c_up}; stayed "
                  f"OFFBOARD, max error {track.max_error_m * 100:.2f} cm; lost by the vehicle: only what the "
                  f"proxy dropped")


def test_short_outage_holds_and_offboard_resumes(lossy):
    p, proxy = lossy.pilot, lossy.proxy
    proxy.set(TO_SERVICE, loss=1.0)
    t0 = p.mark()
    p.settle(2.5)  # > COM_OF_LOSS_T = 1 s, < 1 s + COM_FAIL_ACT_T = 6 s
    proxy.set(TO_SERVICE, loss=0.0)
    p.settle(1.0)
    track = p.track(t0)
    assert "LOITER" in track.modes and "LAND" not in track.modes, (track, p.c.texts[-3:])
    assert any("offboard setpoints lost" in t for _, _, t in p.c.texts)
    assert track.max_error_m < TOL_M, track  # the hold is where it was
    resumed = _offboard_again(lossy)
    REPORT.append(f"  outage 2.5 s: held (LOITER) after COM_OF_LOSS_T, no landing; OFFBOARD accepted again on "
                  f"return, max error {resumed.max_error_m * 100:.2f} cm")


def test_long_outage_lands_and_the_vehicle_flies_again(lossy):
    p, proxy = lossy.pilot, lossy.proxy
    proxy.set(TO_SERVICE, loss=1.0)
    t0 = p.mark()
    end = time.time() + 60
    while p.c.armed() and time.time() < end:  # hold, then land, then disarm on the ground
        time.sleep(0.05)
    outage_ms = p.mark() - t0
    proxy.set(TO_SERVICE, loss=0.0)
    modes = p.track(t0).modes
    assert {"LOITER", "LAND"} <= modes, (modes, p.c.texts[-5:])
    assert not p.c.armed()
    assert p.c.last["LOCAL_POSITION_NED"].z > -0.05
    # the link is back: arm, take off, offboard again
    p.streaming = False

    def fly(c):
        c.set_mode("LOITER")
        arm_and_takeoff(c, 3.0)
        return c.last["LOCAL_POSITION_NED"]

    lpn = p.call(fly, 90)
    p.move_to((lpn.x, lpn.y, -3.0))
    p.streaming = True
    p.settle(1.0)
    resumed = _offboard_again(lossy)
    REPORT.append(f"  outage until disarmed ({outage_ms / 1000:.1f} s sim): hold -> land -> disarm; after the link "
                  f"returned: armed, took off, OFFBOARD, max error {resumed.max_error_m * 100:.2f} cm")


# ------------------------------------------------------------------ client churn
def test_gcs_disappears_and_comes_back(tmp_path):
    svc = ServiceProc(tmp_path, speedup=10, profile="gcs")
    c = svc.client
    port = c.port
    try:
        svc.up()
        arm_and_takeoff(c, 3.0)
        z0 = c.last["LOCAL_POSITION_NED"].z
        t_gone = c.t_ms
        c.close()  # the GCS is gone: its port is closed, the vehicle's datagrams are refused
        time.sleep(1.5)  # up to 15 s of simulation (fewer on a loaded machine: the pacer re-bases)
        back = _client_on(port)
        svc.client = back
        hb = back.wait_type("HEARTBEAT", 10)
        assert hb.get_srcSystem() == 1
        back.wait_type("LOCAL_POSITION_NED", 5)
        assert back.t_ms > t_gone  # the vehicle ran on meanwhile (its clock, not restarted)
        back.wait_sim(t_gone + 10_000, 60)  # 10 s of vehicle time since the GCS left, on the new client
        back.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 5, "HEARTBEAT")
        assert back.armed() and back.mode() == "LOITER"
        assert abs(back.last["LOCAL_POSITION_NED"].z - z0) < 0.05  # still holding its altitude
        ack = back.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        REPORT.append(f"  GCS gone {(back.t_ms - t_gone) / 1000:.0f} s sim and back on the same port: heartbeat "
                      f"and commands again, vehicle held 3 m meanwhile")
    finally:
        svc.close()
    assert "Traceback" not in svc.log()


def _client_on(port: int) -> Client:
    """A Client listening on a given port (a GCS restarted with the same settings)."""
    c = Client.__new__(Client)
    c.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                        dialect="common")
    c.port = port
    c.t_ms = 0
    c.last, c.texts, c.heartbeats, c.sysids = {}, [], [], set()
    c.target, c.listeners, c._chunks, c.tick, c.streamer = 1, [], {}, None, None
    return c


def test_two_ground_stations_and_an_api_client_at_once(tmp_path):
    gcs_a, api = Client(), Client(system_id=254, component_id=191)
    svc = ServiceProc(tmp_path, "--mavlink", f"api@udpout:127.0.0.1:{api.port}", speedup=10, profile="gcs",
                      client=gcs_a)
    try:
        svc.up()
        api.wait_type("HEARTBEAT", 10)
        # a second GCS talks to the GCS link's port and is answered as a peer
        gcs_b = Client(system_id=253)
        addr = next(iter(gcs_a.conn.clients))
        gcs_b.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs_b.conn.port.sendto(gcs_b.conn.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                               .pack(gcs_b.conn.mav), addr)
        gcs_b.conn.clients = {addr}
        gcs_b.conn.clients_last_alive = {addr: time.time()}
        gcs_b.wait_type("HEARTBEAT", 10)
        # each commands the vehicle and every one of them sees the result
        assert api.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        for c in (gcs_a, gcs_b, api):
            c.wait(lambda m, c=c: m.get_type() == "HEARTBEAT" and c.armed(), 10, "armed, seen by all")
        assert gcs_b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 491.0).result == \
            M.MAV_RESULT_ACCEPTED
        for c in (gcs_a, gcs_b, api):
            c.wait(lambda m, c=c: m.get_type() == "LOCAL_POSITION_NED" and m.z < -2.9, 30, "climbing, seen by all")
        gcs_a.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 6.0, M.MAV_PARAM_TYPE_REAL32)
        for c in (gcs_a, gcs_b, api):  # PX4 announces a change on every link
            c.wait_type("PARAM_VALUE", 10, lambda m: m.param_id == "MPC_XY_CRUISE" and m.param_value == 6.0)
        assert gcs_a.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
        api.wait(lambda m: m.get_type() == "HEARTBEAT" and not api.armed(), 60, "landed and disarmed")
        REPORT.append("  two GCS + one API client at once: all saw every heartbeat, arm, climb and PARAM_VALUE; "
                      "commands from each were answered")
        gcs_b.close()
    finally:
        svc.close()
        api.close()
    assert "Traceback" not in svc.log()
