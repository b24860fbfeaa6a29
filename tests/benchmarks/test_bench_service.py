"""Benchmarks of the MAVLink vehicle service.  Not part of the default run:

    .venv/bin/python -m pytest -s tests/benchmarks/test_bench_service.py

Each prints its figure against the target; the machine is shared, so the figures are medians of
several runs where that is cheap.  The vehicle hovers at 3 m (armed, FL controller running) in
every run, with PX4 SITL's default streams on a GCS link and an API link."""

from __future__ import annotations

import math
import os
import re
import resource
import socket
import statistics
import subprocess
import sys
import threading
import tempfile
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from support.service import ROOT  # noqa: E402
from tiltrotor_sitl.mavlink.px4_streams import WHILE_ACTIVE  # noqa: E402
from tiltrotor_sitl.mavlink.streams import PROFILE_RATES_HZ  # noqa: E402

from pymavlink.dialects.v20 import common as M  # noqa: E402  (the dialect the service speaks)


def _out(name: str) -> str:
    """A fresh run folder (a folder holding an earlier run is refused without --overwrite)."""
    return str(Path(tempfile.mkdtemp(prefix=f"bench-service-{name}-")) / "run")


def _sink():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
    s.bind(("127.0.0.1", 0))
    return s


def _drain(socks, stop, counts):
    while not stop.is_set():
        import select
        r, _, _ = select.select(socks, [], [], 0.05)
        for s in r:
            try:
                while True:
                    data, addr = s.recvfrom(65535)
                    counts[s.getsockname()[1]] = counts.get(s.getsockname()[1], 0) + 1
                    counts[("addr", s.getsockname()[1])] = addr
            except BlockingIOError:
                pass


#: a checkout of the baseline (e.g. ``git archive main | tar -x -C /tmp/base``): with it, the
#: speed benchmarks alternate runs of the baseline and of this tree and print both medians and
#: their ratio (the machine is shared: only figures from the same run compare)
BASELINE = os.environ.get("TILTROTOR_BENCH_BASELINE")


#: Zenoh as ``run`` opens it by default (peer, scouting off), listening on a free port so a
#: benchmark never collides with another service's 7447
ZENOH_ON = ("--zenoh-listen", "tcp/127.0.0.1:0")


def _start(args, gcs, api, root: Path = ROOT, zenoh: bool = False):
    cmd = [sys.executable, "-m", "tiltrotor_sitl.cli", "run", *(ZENOH_ON if zenoh else ("--no-zenoh",)),
           "--no-default-links", "--mavlink", f"gcs@udpout:127.0.0.1:{gcs.getsockname()[1]}",
           "--mavlink", f"api@udpout:127.0.0.1:{api.getsockname()[1]}", *args]
    return subprocess.Popen(cmd, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": str(root)})


def _arm_takeoff_packets():
    mav = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    arm = mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
    tko = mav.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan, math.nan,
                                  488.0 + 3.0).pack(mav)
    return arm, tko


def _hovering_service(args, gcs, api, root: Path = ROOT, zenoh: bool = False):
    """Start a service, arm it and take off over the API link as soon as it speaks."""
    for s in (gcs, api):
        s.setblocking(True)
        s.settimeout(60)  # a loaded machine, or numba compiling a fresh tree's cache
    p = _start(args, gcs, api, root, zenoh)
    _, addr = api.recvfrom(65535)
    arm, tko = _arm_takeoff_packets()
    api.sendto(arm, addr)
    api.sendto(tko, addr)
    for s in (gcs, api):
        s.setblocking(False)
    return p, addr


def _speedup_max_figure(root: Path) -> float:
    gcs, api = _sink(), _sink()
    stop = threading.Event()
    counts = {}
    p, _ = _hovering_service(["--speedup", "max", "--duration", "300", "--out", _out("max"),
                              "--state-rate", "50"], gcs, api, root)
    th = threading.Thread(target=_drain, args=([gcs, api], stop, counts), daemon=True)
    th.start()
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    out, _ = p.communicate(timeout=300)
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    stop.set()
    th.join()
    gcs.close()
    api.close()
    m = re.search(r"([\d.]+) s simulated in ([\d.]+) s, ([\d.]+)x real time", out)
    assert m, out
    assert "Armed" in out and "Takeoff complete" in out, out
    cpu_s = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)  # start-up included
    return float(m.group(3)), float(m.group(1)) / cpu_s


def _alternated(figure, runs: int) -> tuple[list[float], list[float]]:
    """``figure(root)`` for this tree and (with TILTROTOR_BENCH_BASELINE) the baseline, alternated."""
    mine, base = [], []
    for _ in range(runs):
        mine.append(figure(ROOT))
        if BASELINE:
            base.append(figure(Path(BASELINE)))
    return mine, base


def _runs(figs: list[float], fmt: str) -> str:
    return ", ".join(fmt.format(f) for f in figs)


def test_speedup_max_with_default_streams_on_both_links():
    """The stop line's figure (wall clock: what a user sees, but it moves with the machine's other
    load) and simulated seconds per CPU second of the service (start-up included; steadier
    on a shared machine)."""
    mine, base = _alternated(_speedup_max_figure, int(os.environ.get("TILTROTOR_BENCH_RUNS", "3")))
    lines = []
    for what, k in (("x real time", 0), ("x per CPU second", 1)):
        med = statistics.median(f[k] for f in mine)
        line = (f"\n[bench] --speedup max, hovering, GCS + API default streams, state table 50 Hz, tlog: "
                f"{med:.0f}{what} (runs: {_runs([f[k] for f in mine], '{:.0f}')}); target >= 200x real time")
        if base:
            bmed = statistics.median(f[k] for f in base)
            line += (f"\n[bench]   baseline {BASELINE}: {bmed:.0f}{what} (runs: {_runs([f[k] for f in base], '{:.0f}')});"
                     f" ratio {med / bmed:.2f}")
        lines.append(line)
    print("".join(lines))


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


#: --speedup 1: seconds of hover the CPU share is measured over (after start-up and takeoff)
RT_WINDOW_S = float(os.environ.get("TILTROTOR_BENCH_RT_S", "60"))
#: the drift benchmark's window (after start-up and takeoff), wall seconds
DRIFT_WINDOW_S = float(os.environ.get("TILTROTOR_BENCH_DRIFT_S", "60"))
#: start-up, arming and the takeoff to 3 m (3.4 simulated s), left out of every window
SETTLE_S = 8.0


def _speedup_1_figure(root: Path) -> float:
    """The service's share of one core over RT_WINDOW_S of hover at --speedup 1 with PX4's
    defaults: both links, Zenoh (nobody subscribed), the state table at 50 Hz and the tlog."""
    gcs, api = _sink(), _sink()
    stop = threading.Event()
    counts = {}
    p, _ = _hovering_service(["--speedup", "1", "--out", _out("rt")], gcs, api, root, zenoh=True)
    th = threading.Thread(target=_drain, args=([gcs, api], stop, counts), daemon=True)
    th.start()
    try:
        time.sleep(SETTLE_S)
        c0, w0 = _cpu_seconds(p.pid), time.monotonic()
        time.sleep(RT_WINDOW_S)
        c1, w1 = _cpu_seconds(p.pid), time.monotonic()
    finally:
        p.terminate()
        p.communicate(timeout=30)
        stop.set()
        th.join()
        gcs.close()
        api.close()
    return (c1 - c0) / (w1 - w0)


def _bound_s(runs_env: str, default_runs: str, window_s: float) -> float:
    """pytest-timeout's bound for a benchmark of alternated runs (the suite's default is 300 s)."""
    return int(os.environ.get(runs_env, default_runs)) * (2 if BASELINE else 1) * (SETTLE_S + window_s + 120)


@pytest.mark.timeout(_bound_s("TILTROTOR_BENCH_RT_RUNS", "3", RT_WINDOW_S))
def test_speedup_1_uses_at_most_2_5_percent_of_a_core():
    """Issue 14 goal 4: <= 2.5 % of a core at --speedup 1 with both links, Zenoh and the state
    table (CPU of the service process from /proc, alternated with the baseline, median)."""
    mine, base = _alternated(_speedup_1_figure, int(os.environ.get("TILTROTOR_BENCH_RT_RUNS", "3")))

    def line(figs):
        share = statistics.median(figs)
        return share, (f"{share * 100:.2f} % of one core over {RT_WINDOW_S:g} s "
                       f"(runs: {_runs([f * 100 for f in figs], '{:.2f}')})")
    share, text = line(mine)
    out = f"\n[bench] --speedup 1, hovering, GCS + API default streams, Zenoh, state table: {text}; target <= 2.5 %"
    if base:
        bshare, btext = line(base)
        out += f"\n[bench]   baseline {BASELINE}: {btext}; ratio {share / bshare:.2f}"
    print(out)


def _paced_stamps(root: Path) -> tuple[list[tuple[float, float]], str]:
    """(wall receive instant s, the vehicle's time_boot_ms / 1000) of every ATTITUDE on the API
    link (100 Hz) over DRIFT_WINDOW_S of hover at --speedup 1, after SETTLE_S; and the stop line.

    A receiver thread only stamps datagrams (time.monotonic, the clock the pacer uses); they
    are parsed after the run, so parsing costs the service no CPU while it is measured."""
    gcs, api = _sink(), _sink()
    stop = threading.Event()
    counts = {}
    p, _ = _hovering_service(["--speedup", "1", "--out", _out("drift")], gcs, api, root, zenoh=True)
    th = threading.Thread(target=_drain, args=([gcs], stop, counts), daemon=True)
    th.start()
    got: list[tuple[float, bytes]] = []
    try:
        api.setblocking(True)
        api.settimeout(0.5)
        t_end = time.monotonic() + SETTLE_S + DRIFT_WINDOW_S
        t_start = t_end - DRIFT_WINDOW_S
        while (now := time.monotonic()) < t_end:
            try:
                data = api.recv(65535)
            except socket.timeout:
                continue
            now = time.monotonic()
            if now >= t_start:
                got.append((now, data))
    finally:
        p.terminate()
        out, _ = p.communicate(timeout=30)
        stop.set()
        th.join()
        gcs.close()
        api.close()
    parser = mavutil.mavlink.MAVLink(None)
    parser.robust_parsing = True
    stamps = []
    for wall, data in got:
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "ATTITUDE":
                stamps.append((wall, m.time_boot_ms * 1e-3))
    return stamps, out


def _fit(xs: list[float], ys: list[float]) -> tuple[float, float]:
    """Least squares slope of ys against xs, and its standard error."""
    n = len(xs)
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx
    res = sum((y - my - slope * (x - mx)) ** 2 for x, y in zip(xs, ys))
    return slope, math.sqrt(res / (n - 2) / sxx)


#: the lower envelope's spans (DRIFT_WINDOW_S / DRIFT_SPANS each: 3 s, ~300 ATTITUDE, at the defaults)
DRIFT_SPANS = 20


def _drift(stamps: list[tuple[float, float]]) -> tuple[float, float, float, float]:
    """simulated/wall - 1 with its standard error, from the lower envelope and from least squares
    over every message: (envelope, its SE, least squares, its SE).

    A datagram leaves when the pacer's absolute deadline for its simulated instant is due, plus
    the wake-up, scheduling and delivery latency.  On a loaded machine that latency has a tail of
    hundreds of ms (the service or this receiver waiting for a core), which least squares
    averages into the slope.  The least-delayed message of each span carries nearly only the
    pacer's own error, so the envelope (the line through the spans' minimum latencies) is the
    drift; its SE is the scatter of those minima about the line."""
    xs = [w for w, _ in stamps]
    span = (xs[-1] - xs[0]) / DRIFT_SPANS
    lows: dict[int, tuple[float, float]] = {}
    for wall, sim in stamps:
        k = min(DRIFT_SPANS - 1, int((wall - xs[0]) / span))
        lat = wall - sim
        if k not in lows or lat < lows[k][1]:
            lows[k] = (wall, lat)
    env, env_se = _fit([w for w, _ in lows.values()], [lat for _, lat in lows.values()])
    ls, ls_se = _fit(xs, [sim for _, sim in stamps])
    return -env, env_se, ls - 1.0, ls_se


@pytest.mark.timeout(_bound_s("TILTROTOR_BENCH_DRIFT_RUNS", "1", DRIFT_WINDOW_S))
def test_pacing_drift_below_0_001_percent():
    """Issue 14 goal 4: the vehicle clock against the wall clock over DRIFT_WINDOW_S at
    --speedup 1, start-up excluded (the stop line's simulated/wall includes it)."""
    runs = int(os.environ.get("TILTROTOR_BENCH_DRIFT_RUNS", "1"))
    variants = [("this tree", ROOT)] + ([(f"baseline {BASELINE}", Path(BASELINE))] if BASELINE else [])
    lines = []
    for _ in range(runs):
        for name, root in variants:
            stamps, out = _paced_stamps(root)
            assert len(stamps) > 50 * DRIFT_WINDOW_S, f"{len(stamps)} ATTITUDE in {DRIFT_WINDOW_S} s\n{out}"
            drift, se, ls, ls_se = _drift(stamps)
            lat = sorted(w - t for w, t in stamps)
            spread_ms = (lat[int(0.99 * len(lat))] - lat[0]) * 1e3
            m = re.search(r"([\d.]+) s simulated in ([\d.]+) s", out)
            whole = f"; stop line {float(m.group(1)) / float(m.group(2)):.5f} (start-up included)" if m else ""
            rebased = re.search(r"behind the wall clock (\d+) times?", out)
            whole += f"; RE-BASED {rebased.group(1)} times (more than 1 s behind)" if rebased else ""
            lines.append(f"\n[bench] --speedup 1 pacing drift, {name}: simulated/wall - 1 = {drift * 100:+.5f} % "
                         f"+- {se * 100:.5f} % (lower envelope of {len(stamps)} ATTITUDE over {DRIFT_WINDOW_S:g} s, "
                         f"{DRIFT_SPANS} spans; least squares over all {ls * 100:+.5f} +- {ls_se * 100:.5f} %, "
                         f"latency p99 - min {spread_ms:.1f} ms){whole}; target |drift| < 0.001 %")
    print("".join(lines))


def test_stream_rates_within_2_percent_over_60_s():
    """Count what each link delivers over 60 s of simulated time (pymavlink clients, --speedup 10)."""
    clients = {}
    for profile in ("gcs", "api"):
        conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, dialect="common")
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
        clients[profile] = conn
    ports = {k: c.port.getsockname()[1] for k, c in clients.items()}
    cmd = [sys.executable, "-m", "tiltrotor_sitl.cli", "run", "--no-zenoh", "--no-default-links", "--speedup", "10",
           "--mavlink", f"gcs@udpout:127.0.0.1:{ports['gcs']}", "--mavlink", f"api@udpout:127.0.0.1:{ports['api']}",
           "--duration", "75", "--out", _out("rates")]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    t_lo, t_hi = 10_000, 70_000  # ms of simulation time
    counts = {k: {} for k in clients}
    t_ms = {k: 0 for k in clients}
    try:
        done = set()
        while len(done) < 2 and p.poll() is None:
            for k, c in clients.items():
                m = c.recv_match(blocking=True, timeout=0.01)
                while m is not None:
                    tb = getattr(m, "time_boot_ms", None)
                    if tb is None and hasattr(m, "time_usec") and m.get_type() != "SYSTEM_TIME":
                        tb = m.time_usec // 1000
                    if tb is not None:
                        t_ms[k] = max(t_ms[k], tb)
                    if t_lo <= t_ms[k] < t_hi:
                        counts[k][m.get_type()] = counts[k].get(m.get_type(), 0) + 1
                    if t_ms[k] >= t_hi:
                        done.add(k)
                    m = c.recv_match(blocking=False)
    finally:
        p.terminate()
        p.wait(30)
    worst = 0.0
    lines = []
    for profile, rates in PROFILE_RATES_HZ.items():
        if profile not in counts:
            continue
        for msgid, hz in rates.items():
            name = mavutil.mavlink.mavlink_map[msgid].msgname
            # a stream that goes out only while its source exists (an orbit) has none in a hover
            expected = 0 if name in WHILE_ACTIVE else 60 * hz * (2 if name == "NAMED_VALUE_FLOAT" else 1)
            got = counts[profile].get(name, 0)
            if name in WHILE_ACTIVE:
                worst = max(worst, float(got > 0))
            elif expected >= 30:  # rates we can judge to 2 % in 60 s (>= 0.5 Hz streams are +-1 message)
                err = abs(got - expected) / expected
                worst = max(worst, err)
            lines.append(f"{profile}:{name}={got}/{expected:g}")
    print(f"\n[bench] stream counts over 60 s of simulation time: worst deviation {worst * 100:.2f} % "
          f"(target 2 %)\n  " + "  ".join(lines))


def test_setpoint_to_control_latency():
    """In process: the service loop at --speedup 1 with a real UDP client; for every setpoint, the
    number of physics steps between its arrival (wall clock mapped to simulation time) and the
    control step that first uses it."""
    from tiltrotor_sitl.core.geodesy import Home
    from tiltrotor_sitl.mavlink.endpoint import MavlinkEndpoint
    from tiltrotor_sitl.mavlink.links import LinkSpec
    from tiltrotor_sitl.mavlink.transports import open_link
    from tiltrotor_sitl.service.pacing import Pacer
    from tiltrotor_sitl.service.loop import Service
    from tiltrotor_sitl.service.vehicle import Vehicle
    from tiltrotor_sitl.cli.run import load_settings
    from tiltrotor_sitl.core.events import SetReference

    client = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, dialect="common")
    link = open_link(LinkSpec("udpout", "127.0.0.1", client.port.getsockname()[1], "api"))
    v = Vehicle(load_settings(None, None), Home(), 1)
    ep = MavlinkEndpoint(v, [link], 0, 0)
    pacer = Pacer(1.0)
    svc = Service(v, ep, pacer, duration_us=14_000_000)
    v.flight.arm(0, v.snapshot)
    v.flight.takeoff(0, v.snapshot, 3.0)
    v.events.extend(v.flight.drain()[0])
    arrival_of = {}  # id(SetReference event) -> arrival (wall clock mapped to simulation µs)
    steps = []
    dt = v.sim.dt_us
    orig_setpoint = v.flight.offboard_setpoint
    poll_arrival = [0.0]
    orig_poll = ep.poll

    def poll(readable, t_us, wall):
        poll_arrival[0] = pacer.sim0_us + (wall - pacer.wall0) * 1e6 * pacer.speedup
        return orig_poll(readable, t_us, wall)

    def setpoint(t_us, snap, sp):
        n = len(v.flight._events)
        res = orig_setpoint(t_us, snap, sp)
        for e in v.flight._events[n:]:
            if isinstance(e, SetReference):
                arrival_of[id(e)] = poll_arrival[0]
        return res
    ep.poll = poll
    v.flight.offboard_setpoint = setpoint
    orig_apply = v.sim.apply

    def apply(events):
        # the loop applies each event just before the advance whose first control step (at
        # v.sim.t_us) uses it (service/loop.py _advance_to)
        for e in events:
            a = arrival_of.pop(id(e), None)
            if a is not None:
                steps.append((v.sim.t_us - (int(a) // dt) * dt) / dt)
        return orig_apply(events)
    v.sim.apply = apply
    th = threading.Thread(target=svc.run, daemon=True)
    th.start()
    client.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
    time.sleep(6.0)  # takeoff
    t_start = time.time()
    k = 0
    while time.time() - t_start < 6.0:
        lpn = client.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1)
        client.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3576, 0.01 * (k % 10), 0,
                                                      -3, 0, 0, 0, 0, 0, 0, 0, 0)
        if k == 5:
            client.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        k += 1
        time.sleep(0.05)
    th.join(timeout=30)
    assert steps, "no setpoint was applied"
    print(f"\n[bench] setpoint -> control at --speedup 1: {len(steps)} setpoints; physics steps from arrival to "
          f"the control step that used it: max {max(steps):.0f}, median {statistics.median(steps):.0f}; "
          f"target <= 1")
    client.close()
