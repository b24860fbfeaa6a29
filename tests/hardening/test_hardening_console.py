"""Issue 11, class 6: the console can never freeze the vehicle, and operator messages are bounded.

The found instance: with stdout unread (a pipe nobody reads), 3000 refused PARAM_SETs (1999
STATUSTEXT/s, each also printed on the loop thread) filled the pipe and blocked the loop for
good.  Here the real service runs with stdout and stderr on pipes that are never read while
a second socket floods it over MAVLink; a legitimate client must keep seeing the vehicle's
clock advance, its heartbeats and its ACKs.  The campaign varies the flood's size, rate and
kind (bad PARAM_SET, unknown parameter, bad and unknown commands, bad setpoints) and the
speed, and the console and the limiter are also driven directly.
"""

from __future__ import annotations

import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from hypothesis import given, settings, strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as v20

from support.mavlink_client import Client
from support.service import ROOT
from tiltrotor_sitl.service import console as con
from tiltrotor_sitl.service import textlimit as tl

M = mavutil.mavlink
REPORT: list[str] = []


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "console and operator-message floods:", *REPORT]))


# ------------------------------------------------------------------ the flood's messages
def _encoder():
    return v20.MAVLink(None, srcSystem=200, srcComponent=190)


def _vehicle_addr(c: Client):
    return next(iter(c.conn.clients))  # where the vehicle's datagrams come from (its link socket)


def _frames(kind: str, n: int) -> list[bytes]:
    mav = _encoder()
    out = []
    for i in range(n):
        if kind == "bad_param_set":  # a known parameter, a refused value that differs each time
            m = mav.param_set_encode(1, 1, b"TR_GAIT", 99 + i, M.MAV_PARAM_TYPE_INT32)
        elif kind == "unknown_param":  # the same refusal text every time: collapsed
            m = mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
        elif kind == "bad_command":  # ARM_DISARM with a bad param1: a DENIED ACK and a text each
            m = mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 2 + i, 0, 0, 0, 0, 0, 0)
        elif kind == "unknown_command":
            m = mav.command_long_encode(1, 1, 31000 + i % 500, 0, 0, 0, 0, 0, 0, 0, 0)
        elif kind == "bad_setpoint":  # a position setpoint with NaN position
            m = mav.set_position_target_local_ned_encode(i, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1101_1111_1000,
                                                         math.nan, math.nan, -3.0, 0, 0, 0, 0, 0, 0, 0, 0)
        elif kind == "mixed":
            return [f for k in ("bad_param_set", "unknown_param", "bad_command", "unknown_command", "bad_setpoint")
                    for f in _frames(k, n // 5)]
        else:
            raise ValueError(kind)
        out.append(m.pack(mav))
    return out


class Unread:
    """The service with stdout and stderr on pipes that this test never reads while it floods."""

    def __init__(self, tmp, speedup: str, profile: str = "api"):
        self.client = Client()
        self.out = tmp / "run"
        cmd = [sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--no-zenoh", "--no-default-links", "--speedup",
               speedup, "--mavlink", f"{profile}@udpout:127.0.0.1:{self.client.port}", "--out", str(self.out)]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def flood(self, frames: list[bytes], pace_every: int = 0) -> None:
        addr = _vehicle_addr(self.client)
        for i, f in enumerate(frames):  # bounded: one pass over the list
            self.attacker.sendto(f, addr)
            if pace_every and i % pace_every == pace_every - 1:
                self.client.recv(0.001)

    def stop(self) -> tuple[int, str, str]:
        """SIGTERM, then read the pipes (for the first time): rc, stdout, stderr."""
        self.proc.send_signal(signal.SIGTERM)
        try:
            out, err = self.proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate(timeout=10)
        return self.proc.returncode, out.decode(errors="replace"), err.decode(errors="replace")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate(timeout=10)
        self.attacker.close()
        self.client.close()


def _texts_since(c: Client, n0: int) -> list[tuple[int, int, str]]:
    return c.texts[n0:]


def _alive_after(c: Client, what: str) -> None:
    """The legit client still gets the clock, heartbeats and an ACK (generous bounded waits)."""
    t0, hb0 = c.t_ms, len(c.heartbeats)
    c.wait_sim(t0 + 3000, timeout=90)
    c.wait(lambda m: len(c.heartbeats) >= hb0 + 2, 60, f"heartbeats after {what}")
    ack = c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION, timeout=15, attempts=5)
    assert ack.result == M.MAV_RESULT_ACCEPTED, ack


def _bounded(texts, sim_span_s: float) -> int:
    """The most STATUSTEXTs the limiter lets out over ``sim_span_s``: two classes' bursts and rates,
    plus one summary per tracked text and per class."""
    return int(2 * (tl.BURST + tl.RATE_HZ * (sim_span_s + 1.0)) + tl.MAX_TRACKED + 2)


# ------------------------------------------------------------------ the found instance and its campaign
@pytest.mark.parametrize("kind,n,pace", [
    ("bad_param_set", 3000, 0),  # the found instance: 3000 refused PARAM_SETs as fast as possible
    ("bad_param_set", 10000, 0),
    ("unknown_param", 3000, 50),  # the same text: collapsed into one "...repeated N times"
    ("bad_command", 3000, 0),
    ("unknown_command", 2000, 20),
    ("bad_setpoint", 3000, 0),
    ("mixed", 5000, 100),
], ids=lambda v: str(v))
def test_a_flood_with_the_console_unread_never_stops_the_vehicle(tmp_path, kind, n, pace):
    svc = Unread(tmp_path, "5")
    c = svc.client
    try:
        c.wait_type("HEARTBEAT", 60)
        c.wait_sim(1000, 60)
        n0, t_flood = len(c.texts), c.t_ms
        svc.flood(_frames(kind, n), pace)
        _alive_after(c, f"{n} x {kind}")
        c.wait_sim(c.t_ms + 1500, 60)  # the limiter's summaries are due within a second
        span_s = (c.t_ms - t_flood) / 1000
        texts = _texts_since(c, n0)
        assert svc.proc.poll() is None
        rc, out, err = svc.stop()
    finally:
        svc.close()
    assert rc == 0, (out[-1500:], err[-1500:])
    assert "Traceback" not in out + err
    stop = re.search(r"stopped at t = .*; console: (\d+) lines dropped; STATUSTEXT: (\d+) repeats collapsed, "
                     r"(\d+) over the rate limit", out)
    assert stop, out[-2000:]
    dropped, collapsed, limited = map(int, stop.groups())
    assert len(texts) <= _bounded(texts, span_s), (len(texts), span_s)
    if kind in ("unknown_param", "bad_setpoint"):  # the same text each time
        assert collapsed > n // 2 and any("...repeated" in t for _, _, t in texts), (collapsed, texts[-3:])
    if kind in ("bad_param_set", "bad_command"):  # a different text each time
        assert limited > 0 and any("messages suppressed (rate limit" in t for _, _, t in texts), texts[-3:]
    REPORT.append(f"  {n} x {kind} (stdout/stderr unread, 5x): clock, heartbeats and ACKs went on; "
                  f"{len(texts)} STATUSTEXT in {span_s:.1f} s sim, {collapsed} collapsed, {limited} over the rate "
                  f"limit; console dropped {dropped} lines; exit 0 with the stop line")


def test_bursts_at_max_speed_fill_the_unread_console_and_only_drop_lines(tmp_path):
    """At --speedup max the rate-limited texts still outrun an unread pipe: bursts of refused
    PARAM_SETs, each followed by about 10 simulated seconds (20 texts let out per burst),
    until far more lines than the pipe and the console queue hold; the console drops and
    counts, the loop goes on.  (A continuous flood at max speed is a different thing: the
    loop then spends its time on the input, about 8000 PARAM_SETs per wall second, and the
    clock follows that; paced runs keep their pace, as the floods above show.)"""
    svc = Unread(tmp_path, "max", profile="minimal")
    c = svc.client
    try:
        c.wait_type("HEARTBEAT", 60)
        c.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 5)  # the clock, at a rate this client can follow
        c.wait_sim(1000, 60)
        t0, n0 = c.t_ms, len(c.texts)
        need = con.QUEUE_LINES + (1 << 16) // 40 + 200  # queue + a 64 KiB pipe of short lines, and more
        mav = _encoder()
        i = 0
        end = time.time() + 240
        for _burst in range(400):  # bounded, and by the wall clock
            if len(c.texts) - n0 >= need or time.time() > end:
                break
            for _ in range(40):
                i += 1
                svc.attacker.sendto(mav.param_set_encode(1, 1, b"TR_GAIT", 99 + i, 6).pack(mav), _vehicle_addr(c))
            t_burst = c.t_ms
            c.wait(lambda m: c.t_ms >= t_burst + 10_000, 30, "10 s of simulation after a burst")
        echoed = len(c.texts) - n0
        assert echoed >= need, (echoed, need)
        _alive_after(c, "the max-speed bursts")
        rc, out, err = svc.stop()
    finally:
        svc.close()
    assert rc == 0 and "Traceback" not in out + err, (out[-1000:], err[-1000:])
    dropped = int(re.search(r"console: (\d+) lines dropped", out)[1])
    assert dropped > 0, out[-1500:]
    REPORT.append(f"  {i} refused PARAM_SETs in bursts over {(c.t_ms - t0) / 1000:.0f} s sim at max speed, console "
                  f"unread: {echoed} texts (each also a console line), the clock went on, {dropped} console lines "
                  f"dropped and counted, exit 0 with the stop line")


# ------------------------------------------------------------------ the console itself
def test_the_console_never_waits_for_an_unread_pipe():
    r, w = os.pipe()
    n = 20_000
    console = con.Console(queue_lines=500, stdout_fd=w, stderr_fd=w)
    done = threading.Event()

    def loop_thread():
        for i in range(n):
            (con.out if i % 2 else con.err)(f"line {i:05d} " + "x" * 60)
        try:
            raise RuntimeError("a traceback goes through the queue too")
        except RuntimeError as exc:
            con.err("Internal error in the test:", exc)
        done.set()

    th = threading.Thread(target=loop_thread, daemon=True)
    th.start()
    try:
        assert done.wait(120), "the writer blocked on an unread console"
        assert console.dropped >= n - 502 - (1 << 16) // 60
        got = bytearray()

        def reader():  # a reader appears (as communicate() at the stop): everything queued drains
            while chunk := os.read(r, 1 << 16):
                got.extend(chunk)

        rd = threading.Thread(target=reader, daemon=True)
        rd.start()
        console.final("the stop line")
        assert console.close(), "the console did not drain within its bound"
    finally:
        os.close(w)
    rd.join(30)
    os.close(r)
    lines = got.decode().splitlines()
    assert lines[-1] == "the stop line"
    assert all(re.fullmatch(r"line \d{5} x{60}", l) for l in lines if l.startswith("line")), "a torn line"
    numbered = sum(l.startswith("line") for l in lines)
    assert numbered + console.dropped >= n  # every line is on the pipe or counted (the traceback may be either)
    REPORT.append(f"  console unit: {n} lines into a 500-line queue on an unread pipe: the writer never waited; "
                  f"{console.dropped} dropped and counted, {numbered} whole lines written, stop line last")


# ------------------------------------------------------------------ the limiter
@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 50_000), st.integers(0, 7), st.sampled_from(["a", "b", "c", "d"]),
                          st.integers(1, 40)), min_size=1, max_size=60))
def test_the_limiter_bounds_each_class_and_never_lets_a_flood_hide_a_critical_text(events):
    lim = tl.TextLimiter()
    t = 0
    sent: list[tuple[int, int, str]] = []
    urgent_offered = 0
    for dt_us, sev, text, repeat in events:
        t += dt_us
        for k in range(repeat):  # bursts at one instant, as one poll of a flooded socket gives
            sent += [(t, s, x) for s, x in lim.offer(t, sev, f"{text}{k % 3}")]
            urgent_offered += sev <= tl.URGENT
        sent += [(t, s, x) for s, x in lim.tick(t)]
    # each class: never more than a burst plus the rate over any interval
    for urgent in (True, False):
        ts = [ts for ts, s, _ in sent if (s <= tl.URGENT) == urgent]
        for i, a in enumerate(ts):
            window = [b for b in ts[i:] if b - a <= 1_000_000]
            assert len(window) <= tl.BURST + tl.RATE_HZ * 1.0 + 1
    # a routine flood takes nothing from the urgent class: its first BURST texts all go out
    if urgent_offered:
        assert any(s <= tl.URGENT for _, s, _ in sent)


def test_the_limiter_collapses_repeats_and_reports_them():
    lim = tl.TextLimiter()
    out = lim.offer(0, 3, "Parameter X refused")
    for k in range(1, 500):
        out += lim.offer(k * 1000, 3, "Parameter X refused")
    assert out == [(3, "Parameter X refused")]
    assert lim.tick(tl.REPEAT_WINDOW_US) == [(3, "Parameter X refused ...repeated 499 times")]
    # a routine flood does not delay a crash report
    for k in range(1000):
        lim.offer(2_000_000, 4, f"refused {k}")
    assert lim.offer(2_000_000, 2, "Crash: ...") == [(2, "Crash: ...")]
    summary = lim.tick(3_000_000)
    assert any(re.fullmatch(r"\d+ messages suppressed \(rate limit 10/s\)", x) for _, x in summary), summary

