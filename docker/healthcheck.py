#!/usr/bin/env python3
"""Container health check: the vehicle answers a ground station's HEARTBEAT with its own.

Sends a GCS HEARTBEAT to the vehicle's link on 127.0.0.1:PORT (the API link's local port,
14580 by default, answers any peer that sends a valid frame) and waits for a HEARTBEAT from
component 1 (the autopilot).  With $TILTROTOR_SIGNING_KEY set (a keyed vehicle admits only
signed peers) the HEARTBEAT is signed with it.  Exit 0 healthy, 1 not (one line saying why).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402


def _signing_key() -> bytes | None:
    try:
        from tiltrotor_sitl.mavlink.signing_keys import load_key
    except ImportError:  # the package is not importable here: no key
        return None
    return load_key(None)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=14580)
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait (default 5)")
    args = p.parse_args(argv)
    conn = mavutil.mavlink_connection(f"udpout:{args.host}:{args.port}", source_system=254, source_component=191)
    try:
        key = _signing_key()
    except Exception as exc:  # a bad key: one line
        print(f"unhealthy: {exc}")
        conn.close()
        return 1
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True, link_id=0)
    deadline = time.monotonic() + args.timeout
    next_hb = 0.0
    try:
        while time.monotonic() < deadline:
            if time.monotonic() >= next_hb:
                conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_hb = time.monotonic() + 0.5
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is not None and msg.get_srcComponent() == 1 and msg.type != mavutil.mavlink.MAV_TYPE_GCS:
                print(f"healthy: HEARTBEAT from system {msg.get_srcSystem()}")
                return 0
    finally:
        conn.close()
    print(f"unhealthy: no vehicle HEARTBEAT on {args.host}:{args.port} within {args.timeout:g} s")
    return 1


if __name__ == "__main__":
    sys.exit(main())
