"""Issue 9: a real MAVProxy session flies a mission and lands with ``land`` (README "Using it
with MAVProxy").

``mavproxy.py`` (PyPI ``MAVProxy``, the dev extra) runs as a user runs it, headless, with
``--master udpin:127.0.0.1:PORT`` on the service's GCS link (the profile QGC and MAVProxy get);
the test types its commands on MAVProxy's standard input (`wp load`, `long DO_SET_MODE`,
`arm throttle`, `land`).  MAVProxy reads commands from stdin
only in its interactive mode: ``--daemon`` and ``--non-interactive`` never read stdin (they
take commands from ``--cmd`` and start-up scripts only), so the session runs interactive with a
pipe for a terminal.  A second, pymavlink, client on the API link watches the vehicle: every wait
is on the vehicle's own clock (``time_boot_ms``) or on a vehicle event, each loop is bounded,
and MAVProxy's process group is killed at the end whatever happened.

The mission (``tests/data/mavproxy_square.waypoints``, QGC WPL 110, as ``wp save`` writes it):
take off to 5 m, two waypoints of a 12 m square, a LOITER_UNLIM at the third corner (the vehicle
waits there for ever), then the landing sequence: DO_LAND_START and a NAV_LAND at home.  PX4
keeps no home at index 0, so the file's line 0 is the take-off itself.  ``land`` is MAVProxy's
DO_LAND_START command: PX4 jumps to the mission's landing sequence.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from support.net import free_udp_port
from support.service import ServiceProc

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"
WAYPOINTS = Path(__file__).resolve().parents[1] / "data" / "mavproxy_square.waypoints"
#: NED (north, east) of the file's corners from home, and its altitude (m above home)
CORNERS_NE = {1: (0.0, 12.0), 2: (12.0, 12.0), 3: (12.0, 0.0)}
ALT_M = 5.0
LOITER_SEQ, LAND_START_SEQ, LAND_SEQ = 3, 4, 5
#: wall-clock bounds, only so that a broken run ends: every wait is for a vehicle event
BOUND_S = 240.0
#: vehicle time the loiter must hold before ``land``: the vehicle does not land by itself
HOLD_MS = 4000

pytestmark = pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy is not installed (pip install MAVProxy)")


class MavproxySession:
    """``mavproxy.py`` in its own process group, commands on stdin, output to a file."""

    def __init__(self, tmp: Path, port: int):
        self.out = tmp / "mavproxy.log"
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}", "--no-state",
             "--state-basedir", str(tmp)],
            cwd=tmp, stdin=subprocess.PIPE, stdout=open(self.out, "w"), stderr=subprocess.STDOUT, text=True,
            start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1", "HOME": str(tmp)})

    def send(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def text(self) -> str:
        return self.out.read_text(errors="replace")

    def close(self) -> None:
        """EOF ends MAVProxy's input loop; then SIGTERM, then SIGKILL, to the whole group."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        for sig, wait_s in ((None, 10), (signal.SIGTERM, 10), (signal.SIGKILL, 10)):
            if sig is not None:
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
            try:
                self.proc.wait(wait_s)
                break
            except subprocess.TimeoutExpired:
                continue
        try:  # children MAVProxy may have started (its modules' helpers)
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _wait(c, mp: MavproxySession, pred, what: str) -> None:
    """Pump the API client until pred() holds; fail if MAVProxy exits or the bound runs out."""
    end = time.monotonic() + BOUND_S
    while not pred():
        if mp.proc.poll() is not None:
            raise AssertionError(f"mavproxy.py exited ({mp.proc.returncode}) waiting for {what}:\n{mp.text()[-3000:]}")
        if time.monotonic() > end:
            raise AssertionError(f"no {what} within {BOUND_S} s; vehicle texts {c.texts[-5:]}; "
                                 f"MAVProxy:\n{mp.text()[-3000:]}")
        c.recv(0.2)


def test_mavproxy_loads_a_mission_flies_it_and_lands_with_land(tmp_path):
    mp_port = free_udp_port()
    svc = ServiceProc(tmp_path / "svc", "--mavlink", f"gcs@udpout:127.0.0.1:{mp_port}", speedup=3).up()
    mp = None
    try:
        c = svc.client
        reached: list[int] = []
        at: dict[int, tuple[float, float, float]] = {}

        def note(m) -> None:
            if m.get_type() == "MISSION_ITEM_REACHED" and m.seq not in reached:
                reached.append(m.seq)
                lpn = c.last.get("LOCAL_POSITION_NED")
                if lpn is not None:
                    at[m.seq] = (lpn.x, lpn.y, lpn.z)
        c.listeners.append(note)

        mp = MavproxySession(tmp_path, mp_port)
        _wait(c, mp, lambda: "Detected vehicle 1:1" in mp.text(), "MAVProxy seeing the vehicle")

        mp.send(f"wp load {WAYPOINTS}")
        _wait(c, mp, lambda: "MISSION_CURRENT" in c.last and c.last["MISSION_CURRENT"].total == 6,
              "the 6-item mission on the vehicle")
        assert "Loaded 6 waypoints" in mp.text()

        # AUTO.MISSION: base_mode CUSTOM_MODE_ENABLED, main mode 4 (AUTO), sub mode 4 (MISSION).
        # ``mode MISSION`` is what a user types, but MAVProxy 1.8.75 + pymavlink 2.4.50 fail it
        # for every PX4 vehicle before sending anything ("required argument is not a float": the
        # mode module passes px4_map's (base, main, sub) tuple as one float): README "MAVProxy"
        mp.send("long DO_SET_MODE 1 4 4")
        _wait(c, mp, lambda: c.mode() == "MISSION", "AUTO.MISSION")
        mp.send("arm throttle")
        _wait(c, mp, c.armed, "armed")

        # the waypoints, then the loiter at the third corner (vehicle events on the API link)
        _wait(c, mp, lambda: LOITER_SEQ in reached, f"item {LOITER_SEQ} (LOITER_UNLIM) reached")
        assert reached[:LOITER_SEQ + 1] == [0, 1, 2, 3], reached
        for seq, (n, e) in CORNERS_NE.items():
            x, y, z = at[seq]
            assert math.hypot(x - n, y - e) < 2.0 and abs(z + ALT_M) < 1.0, (seq, at[seq])
        # LOITER_UNLIM: it waits there, armed and flying, in the mission, until told otherwise
        t_loiter = c.t_ms
        _wait(c, mp, lambda: c.t_ms >= t_loiter + HOLD_MS, f"{HOLD_MS} ms of vehicle time in the loiter")
        assert c.armed() and c.mode() == "MISSION" and LAND_SEQ not in reached
        lpn = c.last["LOCAL_POSITION_NED"]
        assert math.hypot(lpn.x - 12.0, lpn.y) < 2.0 and abs(lpn.z + ALT_M) < 1.0, lpn
        # no fence is configured: the GEOFENCE health bit is absent, so MAVProxy reports no breach
        assert "fence breach" not in mp.text(), mp.text()[-3000:]

        mp.send("land")  # MAV_CMD_DO_LAND_START: the mission's landing sequence
        _wait(c, mp, lambda: "DO_LAND_START: " in mp.text(), "MAVProxy's DO_LAND_START ACK")
        assert "DO_LAND_START: ACCEPTED" in mp.text(), mp.text()[-3000:]
        _wait(c, mp, lambda: not c.armed() and "EXTENDED_SYS_STATE" in c.last
              and c.last["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_ON_GROUND,
              "landed and disarmed")
        lpn = c.last["LOCAL_POSITION_NED"]
        assert abs(lpn.z) < 0.3, lpn
        assert LAND_SEQ in reached, reached
        assert math.hypot(lpn.x, lpn.y) < 1.5, lpn  # NAV_LAND is at home
        assert svc.alive()
    finally:
        if mp is not None:
            mp.close()
        svc.close()
