"""The setpoint streamer repeats what it is given from the client's own socket, and nothing
when paused: checked with pymavlink's decoder on a real loopback socket."""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import common as v20

from support.setpoint_streamer import STREAMER_COMPONENT_ID, SetpointStreamer

FIELDS = [1234, 1, 1, v20.MAV_FRAME_LOCAL_NED, 0b1101_1111_1000, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0.5, 0]


def _socks():
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    return vehicle, client


def _receive(vehicle, n: int, bound_s: float = 60.0) -> list:
    """n datagrams (a bound on a hang only: the child may start slowly on a loaded machine)."""
    vehicle.settimeout(bound_s)
    return [vehicle.recvfrom(1000) for _ in range(n)]


def _drain(vehicle) -> int:
    vehicle.setblocking(False)
    n = 0
    try:
        while True:
            vehicle.recvfrom(1000)
            n += 1
    except BlockingIOError:
        return n


def test_the_last_setpoint_is_repeated_from_the_clients_socket_and_a_pause_stops_it():
    vehicle, client = _socks()
    streamer = SetpointStreamer(client, vehicle.getsockname(), 255, period_s=0.01)
    try:
        streamer.set(FIELDS)
        got = _receive(vehicle, 5)
        parser = v20.MAVLink(None)
        for data, addr in got:
            m = parser.decode(bytearray(data))
            assert addr == client.getsockname()  # one peer: the client's own address
            assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
            assert (m.get_srcSystem(), m.get_srcComponent()) == (255, STREAMER_COMPONENT_ID)
            assert [m.time_boot_ms, m.target_system, m.x, m.y, m.z, m.yaw] == [1234, 1, 1.0, 2.0, -3.0, 0.5]
        streamer.set(None)
        time.sleep(1.0)  # 100 periods for the child to read the pause
        before = _drain(vehicle)
        time.sleep(1.0)
        assert _drain(vehicle) == 0  # paused: nothing more
        assert streamer.stop() == len(got) + before  # every one it sent arrived (loopback)
    finally:
        streamer.stop()
        vehicle.close()
        client.close()
