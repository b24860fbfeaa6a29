"""An offboard setpoint streamer in its own process, so a starved test cannot starve the stream.

A test client in Python shares its process (and the GIL) with the test, its pilot thread, an
in-process proxy or a flood sender; on a loaded 2-core machine that process can be off the CPU
for longer than COM_OF_LOSS_T of *vehicle* time at --speedup > 1 (1 s of vehicle time is
1/speedup s of wall time), and the vehicle then rightly takes the offboard-loss failsafe.  That
is the client's fault, not the vehicle's (issue 10, item 8).  The harness rule:

    a test that must keep OFFBOARD alive hands the stream to a SetpointStreamer
    (``Client.stream_setpoints()``); the test keeps deciding *what* the setpoint is
    (``Client.send_position_target`` sends it at once and hands it to the streamer), the
    streamer repeats the latest one every ``period_s`` of wall time.

The child is tiny (stdlib + pymavlink's encoder, no parsing of the vehicle's stream), sleeps
between sends and so is woken promptly however busy the machine is.  It sends from the
client's own socket (the fd is inherited), so the vehicle, and any proxy between them, sees one
peer; it never reads from it.  Its MAVLink component id is the companion computer's (191), so
its sequence numbers do not interleave with the client's.  A repeated setpoint keeps its
time_boot_ms stamp: the vehicle extrapolates a stamped setpoint from its stamp
(flight/offboard.py ``setpoint_anchor_us``), so a repeat flies exactly what the original asked.

Protocol on the child's stdin, one JSON line each: the 16 fields of
SET_POSITION_TARGET_LOCAL_NED (``set_position_target_local_ned_encode``'s order), or ``null`` to
pause.  At EOF the child prints how many setpoints it sent and exits.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

#: MAV_COMP_ID_ONBOARD_COMPUTER: the streamer is the companion computer of the script
STREAMER_COMPONENT_ID = 191
#: default wall-clock period: 50 Hz, i.e. >= 20 setpoints per COM_OF_LOSS_T at --speedup <= 1,
#: >= 4 at --speedup 10
PERIOD_S = 0.02


class SetpointStreamer:
    def __init__(self, sock: socket.socket, dest: tuple[str, int], system_id: int, period_s: float = PERIOD_S):
        fd = sock.fileno()
        self.proc = subprocess.Popen(
            [sys.executable, __file__, str(fd), dest[0], str(dest[1]), str(system_id), str(period_s)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, pass_fds=(fd,), text=True)
        self.sent: int | None = None

    def set(self, fields: list | None) -> None:
        """The setpoint to repeat from now on (None: pause)."""
        if self.proc.poll() is None:
            self.proc.stdin.write(json.dumps(fields) + "\n")
            self.proc.stdin.flush()

    def stop(self) -> int:
        """Stop the child; the number of setpoints it sent."""
        if self.sent is None:
            try:
                out, _ = self.proc.communicate(timeout=30)
                self.sent = int(out.strip() or 0)
            except (subprocess.TimeoutExpired, ValueError):
                self.proc.kill()
                self.proc.wait(10)
                raise
        return self.sent


def _child(argv: list[str]) -> int:
    import selectors

    from pymavlink.dialects.v20 import common as mav

    fd, host, port, system_id, period_s = int(argv[0]), argv[1], int(argv[2]), int(argv[3]), float(argv[4])
    sock = socket.socket(fileno=fd)
    link = mav.MAVLink(None, srcSystem=system_id, srcComponent=STREAMER_COMPONENT_ID)
    sel = selectors.DefaultSelector()
    sel.register(sys.stdin.fileno(), selectors.EVENT_READ)
    fields, sent, buf = None, 0, b""
    while True:
        if sel.select(period_s):
            chunk = os.read(sys.stdin.fileno(), 65536)
            if not chunk:
                break
            buf += chunk
            *lines, buf = buf.split(b"\n")
            if lines:
                fields = json.loads(lines[-1])
                continue  # a new setpoint: the client sent it itself; repeat it from the next period
        if fields is not None:
            try:
                sock.sendto(link.set_position_target_local_ned_encode(*fields).pack(link), (host, port))
                sent += 1
            except OSError:  # the vehicle's port closed for a moment: the next period tries again
                pass
    sys.stdout.write(f"{sent}\n")
    return 0


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1:]))
