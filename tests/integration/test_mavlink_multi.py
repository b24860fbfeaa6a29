"""Issue 3, item 6 (two vehicles side by side), PX4's default ports, TCP, and the CLI's errors."""

from __future__ import annotations

import math
import random
import socket
import time

import pytest
from pymavlink import mavutil

from support.mavlink_client import Client
from support.service import STARTUP_TIMEOUT_S, ServiceProc, run_cli
from tiltrotor_sitl.cli import run as service_cli

from pymavlink.dialects.v20 import common as M  # noqa: E402  (the dialect the service speaks)


def test_two_instances_have_distinct_ids_and_their_telemetry_does_not_mix(tmp_path):
    # both vehicles send their GCS link to one client port, as two PX4 SITL instances share 14550
    client = Client()
    a = ServiceProc(tmp_path / "a", speedup=20, profile="gcs", client=client, instance=0)
    b = ServiceProc(tmp_path / "b", speedup=20, profile="gcs", client=client, instance=1)
    try:
        client.wait(lambda m: {1, 2} <= client.sysids, 15, "HEARTBEATs of both vehicles")
        by_sys: dict[int, list] = {1: [], 2: []}
        client.listeners.append(lambda m: m.get_type() == "LOCAL_POSITION_NED" and by_sys[m.get_srcSystem()].append(m))
        ids = {}
        client.listeners.append(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MAV_SYS_ID"
                                and ids.__setitem__(m.get_srcSystem(), m))
        for sysid in (1, 2):
            client.mav.param_request_read_send(sysid, 1, b"MAV_SYS_ID", -1)
        client.wait(lambda m: len(ids) == 2, 10, "MAV_SYS_ID of both")
        for sysid, m in ids.items():
            assert mavutil.mavlink.MAVLink_param_value_message  # decoded
            import struct
            assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == sysid
        # only vehicle 2 takes off
        client.target = 2
        arm, ack = client.commands((M.MAV_CMD_COMPONENT_ARM_DISARM, 1),  # back to back: see Client.commands
                                   (M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488 + 2.5))
        assert arm.result == 0 and ack.result == 0 and ack.get_srcSystem() == 2
        client.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 2 and m.z < -2.4, 30,
                    "vehicle 2 at 2.5 m")
        client.wait(lambda m: len(by_sys[1]) > 50, 10, "vehicle 1's positions")
        assert all(m.z == 0.0 for m in by_sys[1])  # vehicle 1 never left the ground
        assert min(m.z for m in by_sys[2]) < -2.4
        hb = {}
        client.wait(lambda m: m.get_type() == "HEARTBEAT" and hb.__setitem__(m.get_srcSystem(), m) is None
                    and len(hb) == 2, 10, "both heartbeats")
        assert not hb[1].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb[2].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        a.stop()
        b.stop()
        client.close()


def test_default_links_use_px4_ports(tmp_path):
    # instance N: API link to 14540+N (14549 above instance 9, as PX4) from local 14580+N, GCS link to 14550
    # from local 18570+N
    n = random.randint(100, 254)
    api_port = service_cli.api_port(n)
    assert api_port == 14549
    try:
        api = Client()
        api.conn.close()
        api.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{api_port}", source_system=255, dialect="common")
    except OSError:
        pytest.skip(f"port {api_port} is taken on this machine")
    s = ServiceProc(tmp_path, speedup=5, profile="minimal", instance=n, default_links=True)
    try:
        # 14549 is every instance above 9's API port: wait for this vehicle's (sysid n+1) among any others
        api.wait_type("HEARTBEAT", STARTUP_TIMEOUT_S, lambda m: m.get_srcSystem() == n + 1)
        assert ("127.0.0.1", 14580 + n) in api.conn.clients
        log = s.wait_log(f"udpout -> 127.0.0.1:14550 (local 127.0.0.1:{18570 + n}",
                         f"udpout -> 127.0.0.1:{api_port} (local 127.0.0.1:{14580 + n}")
        assert f"udpout -> 127.0.0.1:14550 (local 127.0.0.1:{18570 + n}" in log
        assert f"udpout -> 127.0.0.1:{api_port} (local 127.0.0.1:{14580 + n}" in log
        # the API link streams PX4's onboard set: HIGHRES_IMU arrives unasked
        api.wait_type("HIGHRES_IMU", 30, lambda m: m.get_srcSystem() == n + 1)
    finally:
        s.stop()
        api.close()
        s.client.close()


def test_tcpin_link_serves_a_mavproxy_style_client(tmp_path):
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    s = ServiceProc(tmp_path, "--mavlink", f"tcpin:127.0.0.1:{port}", speedup=5, profile="minimal")
    try:
        deadline = time.time() + 10
        conn = None
        while time.time() < deadline:
            try:
                conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, dialect="common",
                                                  retries=0)
                break
            except Exception:
                time.sleep(0.2)
        assert conn is not None
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_PX4
        conn.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                   0, 0, 0, 0, 0, 0)
        assert conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=10) is not None
        conn.close()
    finally:
        s.close()


@pytest.mark.parametrize("args, needle", [
    (["--mavlink", "udpout:127.0.0.1"], "expected SCHEME:HOST:PORT"),
    (["--mavlink", "serial:/dev/ttyS0:57600"], "unsupported scheme"),
    (["--mavlink", "udpout:10.1.2.3:14550"], "--allow-remote"),
    (["--mavlink", "bogus@udpout:127.0.0.1:14550"], "unknown stream profile"),
    (["--param", "MPC_XY_CRUISE=-1"], "MPC_XY_CRUISE"),
    (["--param", "NO_SUCH_PARAM=1"], "unknown parameter"),
    (["--home", "47.3,8.5"], "LAT,LON,ALT"),
    (["--gait", "nosuchgait"], "unknown gait"),
    (["--instance", "300"], "0..254"),
])
def test_bad_arguments_exit_2_with_one_line(args, needle):
    r = run_cli("run", "--no-zenoh", "--no-default-links", "--duration", "1", *args)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr


def test_port_in_use_and_bad_config_exit_2(tmp_path):
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    port = busy.getsockname()[1]
    try:
        r = run_cli("run", "--no-zenoh", "--no-default-links", "--mavlink", f"udpin:127.0.0.1:{port}",
                    "--duration", "1", "--out", str(tmp_path / "r1"))
        assert r.returncode == 2 and "already in use" in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    finally:
        busy.close()
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[vehicle]\nmass_kg = -1\n")
    r = run_cli("run", "--no-zenoh", "--no-default-links", "--mavlink", "minimal@udpout:127.0.0.1:9",
                "--config", str(cfg), "--duration", "1", "--out", str(tmp_path / "r2"))
    assert r.returncode == 2 and "mass_kg" in r.stderr and "Traceback" not in r.stderr
    cfg.write_text("[flight]\noffboard_loss_timeout_s = 0.5\n[controller]\nkp_xy_1_s2 = 3.0\n")
    r = run_cli("run", "--no-zenoh", "--no-default-links", "--mavlink", "minimal@udpout:127.0.0.1:9",
                "--config", str(cfg), "--duration", "0.5", "--speedup", "max", "--out", str(tmp_path / "r3"))
    assert r.returncode == 0, r.stderr
    assert "stopped at t = 0.500 s" in r.stdout


def test_link_specs_follow_the_instance():
    ns = type("A", (), dict(instance=7, no_default_links=False, mavlink=["api@udpin:127.0.0.1:0"],
                            allow_remote=False))()
    specs = service_cli.link_specs(ns)
    assert [(s.scheme, s.port, s.local_port, s.profile) for s in specs] == [
        ("udpout", 14550, 18577, "gcs"), ("udpout", 14547, 14587, "api"), ("udpin", 0, 0, "api")]
    # PX4's px4-rc.mavlink sends every instance above 9 to 14549 (14540+10 would be the GCS port)
    assert [service_cli.api_port(n) for n in (0, 9, 10, 254)] == [14540, 14549, 14549, 14549]
    assert [s.port for s in service_cli.link_specs(ns, 10)][:2] == [14550, 14549]
