"""The real MAVSDK (``mavsdk<4``: its ``mavsdk_server`` ships in the wheel) against the real
service, for the stock MAVSDK-Python examples (tests/integration/test_mavsdk_examples.py).

* The service gets ``--mavlink api@udpout:127.0.0.1:PORT`` (PX4 SITL's API link: the vehicle
  sends first), MAVSDK listens on ``udpin://127.0.0.1:PORT`` and answers the vehicle's
  source port, as ``udp://:14540`` does against PX4 SITL.  PORT and MAVSDK's gRPC port are
  free ports.  The harness's own pymavlink client sits on a ``minimal`` link (a heartbeat).
* The examples' ``asyncio.sleep(s)`` are seconds of *vehicle* time here (:meth:`sleep`),
  on the vehicle's clock as MAVSDK sees it (HIGHRES_IMU's time_usec through telemetry.imu()),
  so a flight is the same at any speed-up and on a loaded machine.
* Every wait is bounded (asyncio.wait_for); mavsdk_server and the service are always stopped.
"""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path

from mavsdk import System

from support.service import ServiceProc
from support.net import free_port

#: the bound on any one wait, wall seconds (a loaded 2-core machine; vehicle-time waits add theirs)
WAIT_S = 90.0
#: the slowest vehicle clock a wait allows for, as a fraction of real time (loaded machine)
MIN_REAL_TIME_FACTOR = 0.2


class MavsdkSession:
    def __init__(self, tmp: Path, *args: str, speedup: float = 3):
        self.speedup = speedup
        self.port = free_port(socket.SOCK_DGRAM)
        self.grpc_port = free_port()
        self.svc = ServiceProc(tmp, "--mavlink", f"api@udpout:127.0.0.1:{self.port}", *args, speedup=speedup,
                               profile="minimal")
        self.drone = System(mavsdk_server_address=None, port=self.grpc_port)
        self.t_us = 0
        self._clock: asyncio.Task | None = None
        self._server = None

    async def __aenter__(self) -> "MavsdkSession":
        try:
            await asyncio.wait_for(self.drone.connect(system_address=f"udpin://127.0.0.1:{self.port}"), WAIT_S)
            self._server = self.drone._server_process  # kept to reap it: _stop_mavsdk_server only kills
            await self.first(self.drone.core.connection_state(), lambda s: s.is_connected, "connected")
            self._clock = asyncio.ensure_future(self._follow_clock())
        except BaseException:
            await self.__aexit__()  # a failed start stops mavsdk_server and the service too
            raise
        return self

    async def __aexit__(self, *exc) -> None:
        if self._clock is not None:
            self._clock.cancel()
        self._server = self._server or self.drone._server_process
        self.drone._stop_mavsdk_server()
        if self._server is not None:
            try:
                self._server.wait(10)
            except Exception:
                pass
        self.svc.close()

    async def _follow_clock(self) -> None:
        async for imu in self.drone.telemetry.imu():
            self.t_us = max(self.t_us, imu.timestamp_us)

    async def first(self, stream, pred, what: str, timeout: float = WAIT_S):
        """The first item of a MAVSDK stream that satisfies ``pred`` (bounded)."""
        async def scan():
            async for item in stream:
                if pred(item):
                    return item
        try:
            return await asyncio.wait_for(scan(), timeout)
        except asyncio.TimeoutError:
            raise AssertionError(f"no {what} within {timeout:g} s; service log:\n{self.svc.log()[-2000:]}") from None

    async def sleep(self, seconds: float) -> None:
        """The example's ``asyncio.sleep(seconds)``, in vehicle time."""
        if self.t_us == 0:
            await self.first(self.drone.telemetry.imu(), lambda i: i.timestamp_us > 0, "vehicle clock")
            await asyncio.sleep(0.1)
        target = self.t_us + int(seconds * 1e6)

        async def until():
            while self.t_us < target:
                await asyncio.sleep(0.02)
        bound = seconds / (self.speedup * MIN_REAL_TIME_FACTOR) + WAIT_S
        try:
            await asyncio.wait_for(until(), bound)
        except asyncio.TimeoutError:
            raise AssertionError(f"the vehicle clock did not advance {seconds} s; log:\n{self.svc.log()[-2000:]}") \
                from None

    async def healthy(self) -> None:
        """The examples' wait for a global position estimate and home."""
        await self.first(self.drone.telemetry.health(),
                         lambda h: h.is_global_position_ok and h.is_home_position_ok, "global position and home")

    def alive(self) -> bool:
        return self.svc.alive()

    def log(self) -> str:
        return self.svc.log()
