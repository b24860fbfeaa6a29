"""The MAVLink telemetry payload path in isolation: CPU nanoseconds per frame.

    .venv/bin/python -m pytest -s tests/benchmarks/test_bench_telemetry.py
    TILTROTOR_BENCH_BASELINE=/tmp/base .venv/bin/python -m pytest -s tests/benchmarks/test_bench_telemetry.py

What is timed is what ``MavlinkEndpoint.publish`` does per loop iteration once the streams due
are known: ``Telemetry.begin(snapshot, status)``, then for each link's due message
``Telemetry.payloads(msgid)`` and ``Framer.frame`` (no schedules, sockets or tlog: those are
the loop's).  The input is the same for every tree: a vehicle arms, takes off to 3 m and hovers
(in process, the real core and flight logic, 10 ms iterations as at ``--speedup max``); the
snapshots and both default links' due lists (PX4's GCS and API profiles) are recorded first,
then replayed through a fresh Telemetry and two Framers per round.

Each tree runs in its own subprocess (``python this_file ROOT``, with ``PYTHONPATH=ROOT``),
this tree and the baseline (TILTROTOR_BENCH_BASELINE) alternated, so both are measured in the
same run on this shared machine; the figure is the median over rounds of CPU time per frame.
The worker also prints a digest of every frame it built: equal digests mean the two trees
framed identical bytes for identical snapshots (it is printed, not asserted: a baseline whose
core flies differently would legitimately differ).
"""

from __future__ import annotations

import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BASELINE = os.environ.get("TILTROTOR_BENCH_BASELINE")

#: simulated seconds recorded (the vehicle takes off for ~5 s, then hovers)
SIM_S = float(os.environ.get("TILTROTOR_BENCH_TELEMETRY_S", "20"))
ITER_US = 10_000  # the telemetry grid at --speedup max (10 ms: the fastest default stream)


def _record(sim_s: float):
    """[(snapshot, status, [(link index, [msgid, ...]), ...]), ...] of a take-off and hover."""
    from tiltrotor_sitl.cli.run import load_settings
    from tiltrotor_sitl.core.geodesy import Home
    from tiltrotor_sitl.mavlink.codec import Telemetry
    from tiltrotor_sitl.mavlink.streams import StreamSchedule
    from tiltrotor_sitl.service.vehicle import Vehicle

    v = Vehicle(load_settings(None, None), Home(), 1, console=lambda line: None)
    streamable = Telemetry(v, v.geo, 0).streamable
    schedules = [StreamSchedule(profile, 0, streamable) for profile in ("gcs", "api")]
    v.flight.arm(0, v.snapshot)
    v.flight.takeoff(0, v.snapshot, 3.0)
    sim = v.sim
    out = []
    n = ITER_US // sim.dt_us
    while sim.t_us < sim_s * 1e6:
        events, _, _ = v.flight.drain()
        sim.apply(events)
        snap = sim.advance(n)
        v.snapshot = snap
        v.flight.tick(snap.t_us, snap)
        dues = [(k, due) for k, s in enumerate(schedules) if (due := s.due(snap.t_us))]
        out.append((snap, v.status(), dues))
    return v, out


def _round(v, rec, digest=None) -> tuple[int, int]:
    """One replay through a fresh Telemetry and two Framers: (CPU ns, frames).  Each link's
    frames are dropped after their iteration, as the endpoint sends and forgets them."""
    from tiltrotor_sitl.mavlink.codec import P, Telemetry
    from tiltrotor_sitl.mavlink.wire import Framer

    tel = Telemetry(v, v.geo, 0)
    framers = [Framer(1), Framer(1)]
    crc = {m: p.crc_extra for m, p in P.items()}
    n = 0
    t0 = time.process_time_ns()
    if hasattr(Framer, "frame_each"):  # as this tree's MavlinkEndpoint.publish does it
        current = tel.current
        for snap, status, dues in rec:
            tel.begin(snap, status)
            for k, due in dues:
                out = []
                framers[k].frame_each(due, current, out)
                n += len(out)
                if digest is not None:
                    digest.update(b"".join(out))
    else:
        for snap, status, dues in rec:
            tel.begin(snap, status)
            for k, due in dues:
                frame = framers[k].frame
                out = []
                for msgid in due:
                    c = crc[msgid]
                    for payload in tel.payloads(msgid):
                        out.append(frame(msgid, c, payload))
                n += len(out)
                if digest is not None:
                    digest.update(b"".join(out))
    return time.process_time_ns() - t0, n


def worker(rounds: int) -> dict:
    import gc
    t0 = time.process_time()
    v, rec = _record(SIM_S)
    record_s = time.process_time() - t0
    digest = hashlib.sha256()
    _, frames = _round(v, rec, digest)  # warm-up, and the digest
    gc.collect()
    gc.freeze()
    per = []
    for _ in range(rounds):
        dt, n = _round(v, rec)
        per.append(dt / n)
    return {"ns_per_frame": statistics.median(per), "runs": per, "frames": frames,
            "frames_per_sim_s": frames / SIM_S, "digest": digest.hexdigest()[:16], "record_s": record_s}


def _measure(root: Path, rounds: int) -> dict:
    out = subprocess.run([sys.executable, __file__, str(root), str(rounds)], cwd=root, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(root)}, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def _runs(results: list[dict]) -> str:
    return ", ".join(f"{r['ns_per_frame']:.0f}" for r in results)


def test_telemetry_ns_per_frame():
    """Median CPU ns per frame (begin + payloads + frame) for this tree and, alternated in the
    same run, the baseline; issue 14's target is <= 3 us per frame."""
    reps = int(os.environ.get("TILTROTOR_BENCH_RUNS", "3"))
    rounds = int(os.environ.get("TILTROTOR_BENCH_ROUNDS", "5"))
    mine, base = [], []
    for _ in range(reps):
        mine.append(_measure(ROOT, rounds))
        if BASELINE:
            base.append(_measure(Path(BASELINE), rounds))
    med = statistics.median(r["ns_per_frame"] for r in mine)
    line = (f"\n[bench] telemetry payload path (begin + payloads + frame, both default links, {SIM_S:g} s take-off "
            f"and hover, {mine[0]['frames_per_sim_s']:.0f} frames per simulated second): {med:.0f} ns per frame "
            f"(runs: {_runs(mine)}); target <= 3000; digest {mine[0]['digest']}")
    if base:
        bmed = statistics.median(r["ns_per_frame"] for r in base)
        line += (f"\n[bench]   baseline {BASELINE}: {bmed:.0f} ns per frame "
                 f"(runs: {_runs(base)}); ratio {bmed / med:.2f}x faster; "
                 f"digest {base[0]['digest']} ({'identical frames' if base[0]['digest'] == mine[0]['digest'] else 'FRAMES DIFFER'})")
    print(line)


if __name__ == "__main__":
    print(json.dumps(worker(int(sys.argv[2]) if len(sys.argv) > 2 else 5)))
