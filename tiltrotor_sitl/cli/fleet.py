"""``tiltrotor-sitl run --count N``: a fleet of N vehicles, as PX4's multi-vehicle SITL and ArduPilot's
``sim_vehicle.py --count`` start them (README "Fleets").

* Vehicle k (0..N-1) is instance ``i = --instance + k``: system id i+1 and PX4's ports for instance i
  (``run.link_specs``: GCS 18570+i -> 14550, API 14580+i -> 14540+i, 14549 above instance 9).
* Homes on a square grid ``--spacing`` metres apart, in the local ENU frame of ``--home`` (x east,
  y north): vehicle k at east ``(k mod C)·M``, north ``(k div C)·M`` with ``C = ceil(sqrt(N))`` columns.
  Each vehicle's own local frame (LOCAL_POSITION_NED, the state table) has its origin at its own home,
  as each PX4 instance's EKF origin is where it was spawned.
* Run folders: ``--out DIR`` gives ``DIR/i<i>`` per vehicle; by default ``runs/run-<time>-i<i>``.
* Zenoh: keys are already per vehicle (``<prefix>/<sysid>/...``, zenoh_sink.py).  One session for
  the whole fleet by default (listening on 7447+``--instance``); ``--zenoh-session each`` opens one per
  vehicle (7447+i), the layout measured against it (README "Fleets").

Where the vehicles run: by default one process, one thread per vehicle, each thread the unchanged
``service.loop.Service`` of one vehicle (its own selector, pacer and guards).  ``--processes`` runs each
vehicle in its own process instead (``multiprocessing`` spawn; each child is ``run`` for one
instance).  The default is the layout the fleet benchmark measured cheaper (tests/benchmarks/
test_bench_fleet.py, README "Fleets").  A vehicle thread that raises is reported on stderr and ends
alone; the others fly on.  SIGINT/SIGTERM/SIGHUP/SIGQUIT stop every vehicle, each closing its links,
sinks and run folder (Service.close), then the shared Zenoh session closes.
"""

from __future__ import annotations

import argparse
import copy
import math
import multiprocessing
import resource
import signal
import sys
import threading
from datetime import datetime
from pathlib import Path
from typing import Callable

from ..core.geodesy import Home, LocalGeodetic
from ..errors import CliError
from ..service import console as con
from .run_vehicle import build_vehicle, check_run_options, default_out, parse_home, report_vehicle

#: system ids are 1..255 and instance i has id i+1, so a fleet ends at instance 254
MAX_INSTANCE = 254
#: default distance between two neighbouring homes (metres): well clear of the 0.5 m airframe
DEFAULT_SPACING_M = 5.0
#: farthest a grid may reach from --home (metres); the geodesy stays exact (pymap3d) far beyond this
MAX_GRID_EXTENT_M = 100_000.0
#: file descriptors one vehicle holds in the one-process layout: GCS + API sockets, the loop's
#: wake-up socketpair, its epoll, flight.tlog and state.csv, and slack (a Zenoh session per vehicle adds
#: its own threads and sockets: ZENOH_FDS)
FDS_PER_VEHICLE = 8
ZENOH_FDS = 16
#: descriptors the process needs besides its vehicles (interpreter, numba cache, shared Zenoh session)
FDS_BASE = 64
#: how often the fleet's main thread wakes to notice a stop signal or a finished vehicle (wall s)
JOIN_POLL_S = 0.2


def parse_fleet_size(count: str | None, spacing: str | None) -> tuple[int, float]:
    """``--count`` and ``--spacing`` as numbers, or one CLI line (they are parsed here, not by argparse,
    so that a bad value is one line and exit 2 like every other refusal)."""
    try:
        n = int(count) if count is not None else 1
    except ValueError:
        raise CliError(f"--count {count!r}: must be a whole number of vehicles 1..{MAX_INSTANCE + 1}") from None
    try:
        m = float(spacing) if spacing is not None else DEFAULT_SPACING_M
    except ValueError:
        raise CliError(f"--spacing {spacing!r}: must be metres > 0") from None
    if not 1 <= n <= MAX_INSTANCE + 1:
        raise CliError(f"--count {n}: must be 1..{MAX_INSTANCE + 1} (system ids 1..255)")
    if not (math.isfinite(m) and 0 < m <= MAX_GRID_EXTENT_M):
        raise CliError(f"--spacing {spacing}: must be metres in (0, {MAX_GRID_EXTENT_M:g}]")
    return n, m


def add_fleet_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("Fleets (README \"Fleets\")")
    g.add_argument("--count", default=None, metavar="N",
                   help="run N vehicles: instances --instance .. --instance+N-1, system ids instance+1, PX4's "
                        "ports per instance (default 1)")
    g.add_argument("--spacing", default=None, metavar="M",
                   help=f"metres between neighbouring homes on the fleet's square grid, east then north of --home "
                        f"(default {DEFAULT_SPACING_M:g})")
    g.add_argument("--processes", action="store_true",
                   help="one process per vehicle instead of one thread per vehicle in this process")
    g.add_argument("--zenoh-session", choices=("shared", "each"), default="shared",
                   help="one Zenoh session for the fleet (default) or one per vehicle (listening on 7447+instance)")


def grid_offsets_en_m(count: int, spacing: float) -> list[tuple[float, float]]:
    """(east, north) of each vehicle's home from --home: a square grid, row by row (module doc)."""
    cols = max(1, math.ceil(math.sqrt(count)))
    return [((k % cols) * spacing, (k // cols) * spacing) for k in range(count)]


def fleet_homes(home: Home, count: int, spacing: float) -> list[Home]:
    geo = LocalGeodetic(home)
    homes = []
    for e, n in grid_offsets_en_m(count, spacing):
        lat, lon, alt = geo.enu_to_geodetic_exact(e, n, 0.0)
        homes.append(Home(lat, lon, home.alt_m))
    return homes


def check_fleet(args) -> None:
    """Refuse a fleet that cannot start, before anything opens (one line each)."""
    n, base = args.count, args.instance
    if not 0 <= base <= MAX_INSTANCE or base + n - 1 > MAX_INSTANCE:
        raise CliError(f"--instance {base} --count {n}: the last instance {base + n - 1} must be <= {MAX_INSTANCE} "
                       f"(system id = instance + 1 <= 255)")
    cols = math.ceil(math.sqrt(n))
    if (cols - 1) * args.spacing > MAX_GRID_EXTENT_M:
        raise CliError(f"--spacing {args.spacing:g} --count {n}: the grid reaches {(cols - 1) * args.spacing:g} m "
                       f"from --home; at most {MAX_GRID_EXTENT_M:g} m")
    if args.mavlink:
        raise CliError("--mavlink with --count: every vehicle would open the same URL; a fleet uses PX4's default "
                       "ports per instance (README \"Fleets\")")
    if args.no_default_links:
        raise CliError("--no-default-links with --count: a fleet's vehicles are reached on PX4's default ports")
    each = args.zenoh_session == "each" and not getattr(args, "no_zenoh", True)
    if each and (getattr(args, "zenoh_listen", None) or getattr(args, "zenoh_config", None)):
        raise CliError("--zenoh-session each with --zenoh-listen/--zenoh-config: every vehicle's session would "
                       "listen on the same endpoint; use the shared session")
    if not args.processes:
        need = FDS_BASE + n * (FDS_PER_VEHICLE + (ZENOH_FDS if each else 0))
        soft, _hard = resource.getrlimit(resource.RLIMIT_NOFILE)
        if soft != resource.RLIM_INFINITY and need > soft:
            raise CliError(f"--count {n}: needs about {need} file descriptors, the limit (ulimit -n) is {soft}")


def vehicle_args(args, k: int, home: Home, out: Path):
    """The ``run`` options of fleet vehicle k (its instance, home and run folder; no --count)."""
    a = copy.copy(args)
    a.instance = args.instance + k
    a.count = a.spacing = None
    a.home = f"{home.lat_deg!r},{home.lon_deg!r},{home.alt_m!r}"
    a.out = str(out)
    return a


def run_fleet(args, console: con.Console, early: list[int], *, run_one: Callable) -> int:
    """``run --count``: ``run_one`` is ``run``'s own command (cli/run.py, passed in: it imports this module),
    what each process of ``--processes`` runs for its instance."""
    args = copy.copy(args)
    args.count, args.spacing = parse_fleet_size(args.count, args.spacing)
    check_fleet(args)
    check_run_options(args)
    homes = fleet_homes(parse_home(args.home), args.count, args.spacing)
    stamp = datetime.now()
    per = [vehicle_args(args, k, h, Path(args.out) / f"i{args.instance + k}" if args.out
                        else default_out(args.instance + k, stamp)) for k, h in enumerate(homes)]
    con.out(f"tiltrotor-sitl: fleet of {args.count} (instances {args.instance}..{args.instance + args.count - 1}), "
            f"homes {args.spacing:g} m apart on a {math.ceil(math.sqrt(args.count))}-column grid east/north of "
            f"--home, {'one process per vehicle' if args.processes else 'one process'}")
    if args.processes:
        return _run_processes(per, early, run_one)
    return _run_threads(args, per, console, early)


# ---------------------------------------------------------------- one process, a thread per vehicle
def _shared_session(args):
    if getattr(args, "no_zenoh", True) or args.zenoh_session == "each":
        return None
    from ..telemetry.zenoh_config import open_session, service_config
    return open_session(service_config(args, args.instance), "fleet telemetry")


def _run_threads(args, per: list, console: con.Console, early: list[int]) -> int:
    session = _shared_session(args)
    built = []
    try:
        for a in per:
            built.append(build_vehicle(a, a.instance, parse_home(a.home), Path(a.out), zenoh_session=session))
    except BaseException:
        for b in built:
            b.service.close()
        if session is not None:
            session.close()
        raise
    stop = threading.Event()

    def stop_all(*_args) -> None:
        stop.set()
        for b in built:
            b.service.request_stop()

    old = {}
    from ..service.loop import STOP_SIGNALS
    for sig in STOP_SIGNALS:
        try:
            old[sig] = signal.signal(sig, stop_all)
        except ValueError:  # not the main thread (a test drives the command from a thread)
            pass
    if early:
        stop_all()
    threads = [threading.Thread(target=_fly, args=(b,), name=f"vehicle-i{a.instance}", daemon=True)
               for a, b in zip(per, built)]
    try:
        for t in threads:
            t.start()
        for t in threads:  # short joins: the main thread must run the signal handler
            while t.is_alive():
                t.join(JOIN_POLL_S)
    finally:
        stop_all()
        for t in threads:
            t.join()
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if session is not None:
            try:
                session.close()
            except Exception as exc:
                con.err(f"closing the fleet's Zenoh session failed: {exc}")
    for b in built:
        if hasattr(b.service, "wall_end"):
            report_vehicle(b, console)
    return 0


def _fly(built) -> None:
    """One vehicle's loop; whatever escapes it ends this vehicle only (the others fly on)."""
    try:
        built.service.run()
    except BaseException as exc:  # noqa: BLE001 - a thread's end must not pass silently
        con.err(f"vehicle sysid {built.vehicle.system_id}: its loop ended:", exc)


# ---------------------------------------------------------------- a process per vehicle
def _child(a, run_command) -> None:
    """A fleet vehicle's process: ``run`` for one instance (errors as the CLI gives them, exit 2)."""
    try:
        sys.exit(run_command(a))
    except CliError as exc:
        print(f"tiltrotor-sitl run: error: instance {a.instance}: {exc}", file=sys.stderr)
        sys.exit(2)


def _run_processes(per: list, early: list[int], run_one: Callable) -> int:
    ctx = multiprocessing.get_context("spawn")  # no fork of a process holding numba/Zenoh threads
    procs = [ctx.Process(target=_child, args=(a, run_one), name=f"vehicle-i{a.instance}") for a in per]
    stop = threading.Event()

    def stop_all(*_args) -> None:
        stop.set()
        for p in procs:
            if p.pid is not None and p.exitcode is None:
                try:
                    p.terminate()  # SIGTERM: the child's loop stops and closes its run folder
                except OSError:
                    pass

    from ..service.loop import STOP_SIGNALS
    old = {}
    for sig in STOP_SIGNALS:
        try:
            old[sig] = signal.signal(sig, stop_all)
        except ValueError:
            pass
    try:
        for p in procs:
            if stop.is_set() or early:
                break
            p.start()
        for p in procs:
            while p.pid is not None and p.exitcode is None:
                p.join(JOIN_POLL_S)
    finally:
        stop_all()
        for p in procs:
            if p.pid is not None:
                p.join()
        for sig, handler in old.items():
            signal.signal(sig, handler)
    failed = [p.name for p in procs if p.exitcode not in (0, None, -signal.SIGTERM)]
    if failed:
        con.err(f"tiltrotor-sitl: fleet: {', '.join(failed)} ended with an error (the others ran on)")
    return 0
