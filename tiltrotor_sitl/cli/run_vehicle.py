"""One vehicle of ``tiltrotor-sitl run``, built and reported: its settings, PX4's links for its instance,
its sinks (MAVLink, Zenoh, Foxglove, the run folder) and the loop (``build_vehicle``), and its stop lines
(``report_vehicle``).  ``run`` (cli/run.py) flies one; ``run --count`` (cli/fleet.py) several."""

from __future__ import annotations

import dataclasses
import importlib
import math
import os
import time
from datetime import datetime
from pathlib import Path

from ..service import console as con
from ..errors import CliError, ConfigError, GaitError
from ..flight.severity import Severity
from ..core.gait import check_gait, get_gait
from ..core.geodesy import Home
from .config_file import load_cli_config
from ..mavlink.signing import SigningPolicy, timestamp_from_unix
from ..mavlink.signing_keys import KEY_ENV, load_key
from ..core.sim import Simulation
from ..service.param_table import ParamStore, Settings

GCS_PORT = 14550
API_PORT = 14540
#: PX4 SITL's local ports for its GCS and API links (+ instance)
GCS_LOCAL_PORT = 18570
API_LOCAL_PORT = 14580
#: PX4 gives instances 0..9 their own API port 14540+N and sends every later one to 14549
API_MAX_OWN_PORT_INSTANCE = 9
API_SHARED_PORT = 14549
#: at --speedup max, telemetry is sent once this much has gathered on a link (< one datagram)
COALESCE_BYTES = 1000


# ---------------------------------------------------------------- extra sinks (Zenoh, ...)
def _zenoh_module():
    try:
        mod = importlib.import_module("tiltrotor_sitl.cli.zenoh_args")
    except ModuleNotFoundError as exc:
        if exc.name == "tiltrotor_sitl.cli.zenoh_args":
            return None
        raise
    if hasattr(mod, "add_zenoh_arguments") and hasattr(mod, "sink_from_args"):
        return mod
    return None


def build_extra_sinks(args, system_id: int, instance: int, *, zenoh_session=None) -> list:
    """Every TelemetrySink besides MAVLink (the Zenoh publisher when that module is present)."""
    sinks = []
    mod = _zenoh_module()
    if mod is not None:
        sink = mod.sink_from_args(args, system_id, instance, session=zenoh_session)
        if sink is not None:
            sinks.append(sink)
    if getattr(args, "foxglove", None) is not None:
        from ..telemetry.foxglove_sink import FoxgloveSink
        port = args.foxglove + instance if args.foxglove else 0
        if not 0 <= port <= 65535:
            raise CliError(f"--foxglove {args.foxglove}: not a port for instance {instance}")
        host = "0.0.0.0" if args.allow_remote else "127.0.0.1"
        try:
            sink = FoxgloveSink(system_id, host=host, port=port, rate_hz=args.foxglove_rate_hz)
        except Exception as exc:  # the SDK's error for a port in use
            raise CliError(f"--foxglove: cannot serve on {host}:{port}: {exc}") from None
        con.out(f"foxglove: ws://{host}:{sink.port} (Foxglove WebSocket, {args.foxglove_rate_hz:g} Hz)")
        sinks.append(sink)
    return sinks


# ---------------------------------------------------------------- building blocks
def load_settings(config_path: str | None, gait: str | None, preset: str | None = None) -> Settings:
    """SimConfig defaults + --preset + --config + --gait (presets.py's precedence; the one loader,
    config_file.py), then what the service requires: a ground plane, rotors at rest, the vehicle
    at home."""
    loaded = load_cli_config(config_path, preset)
    try:
        sim = loaded.sim.replace(gait=gait) if gait else loaded.sim
        sim = sim.replace(plant=dataclasses.replace(sim.plant, ground=True),
                          simulation=dataclasses.replace(sim.simulation, initial_rotor_speed_rad_s=0.0,
                                                         initial_position_enu_m=(0.0, 0.0, 0.0)))
        check_gait(get_gait(sim.gait), sim)
    except ConfigError as exc:
        raise CliError(f"config: {exc}") from None
    except GaitError as exc:
        raise CliError(f"gait: {exc}") from None
    return Settings(sim, loaded.sections["flight"])


def apply_params(settings: Settings, assignments: list[str], system_id: int) -> Settings:
    store = ParamStore(settings, system_id)
    for a in assignments:
        if "=" not in a:
            raise CliError(f"--param {a!r}: expected NAME=VALUE")
        name, _, val = a.partition("=")
        name = name.strip().upper()
        try:
            value = float(val)
        except ValueError:
            raise CliError(f"--param {a!r}: {val!r} is not a number") from None
        try:
            store.settings = store.with_value(name, value)
        except ConfigError as exc:
            raise CliError(f"--param {name}: {exc.reason}") from None
    return store.settings


def _is_loopback(host: str) -> bool:
    from ..mavlink.links import _is_loopback as loopback
    return loopback(host)


def api_port(n: int) -> int:
    """The API (offboard) link's remote port of instance ``n``: 14540+n, and 14549 for every instance above 9,
    as PX4's ROMFS init.d-posix/px4-rc.mavlink does (14540+10 would be the GCS port 14550)."""
    return API_PORT + n if n <= API_MAX_OWN_PORT_INSTANCE else API_SHARED_PORT


def link_specs(args, n: int | None = None):
    from ..mavlink.links import LinkSpec, parse_link
    n = args.instance if n is None else n
    specs = []
    if not args.no_default_links:
        specs.append(LinkSpec("udpout", "127.0.0.1", GCS_PORT, "gcs", GCS_LOCAL_PORT + n,
                              text=f"gcs@udpout:127.0.0.1:{GCS_PORT}"))
        specs.append(LinkSpec("udpout", "127.0.0.1", api_port(n), "api", API_LOCAL_PORT + n,
                              text=f"api@udpout:127.0.0.1:{api_port(n)}"))
    for text in args.mavlink:
        specs.append(parse_link(text, allow_remote=args.allow_remote))
    return specs


#: what a run folder holds (recorder.RunRecorder); a folder with any of them is an earlier run
RUN_FILES = ("flight.tlog", "state.csv")


def check_run_folder(out: Path, overwrite: bool) -> None:
    """Refuse an --out that is not a folder, or that holds an earlier run (README "Hardening report": its tlog
    was silently overwritten), unless ``--overwrite``."""
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out}: exists and is not a folder")
    found = [name for name in RUN_FILES if os.path.lexists(out / name)]
    if found and not overwrite:
        raise CliError(f"--out {out}: holds an earlier run ({', '.join(found)}); choose another folder, or give "
                       f"--overwrite to replace it")


# ---------------------------------------------------------------- one vehicle
def check_instance(n: int) -> int:
    if not 0 <= n <= 254:
        raise CliError(f"--instance {n}: must be 0..254 (system id N+1 must fit 1..255)")
    return n


def parse_home(text: str | None) -> Home:
    try:
        return Home.parse(text) if text else Home()
    except ConfigError as exc:
        raise CliError(f"--home {text}: {exc.reason}") from None


def default_out(n: int, stamp: datetime | None = None) -> Path:
    return Path("runs") / f"run-{stamp or datetime.now():%Y%m%d-%H%M%S}-i{n}"


def check_run_options(args) -> None:
    """The options every vehicle of a run shares, refused before anything opens."""
    from ..telemetry.recorder import DEFAULT_MAX_LOG_MB
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise CliError(f"--duration {args.duration}: must be > 0 simulated seconds")
    if not (math.isfinite(args.state_rate) and args.state_rate >= 0):
        raise CliError(f"--state-rate {args.state_rate}: must be >= 0")
    max_log_mb = DEFAULT_MAX_LOG_MB if args.max_log_mb is None else args.max_log_mb
    if not (math.isfinite(max_log_mb) and max_log_mb > 0):
        raise CliError(f"--max-log-mb {args.max_log_mb}: must be > 0 (MB)")


@dataclasses.dataclass
class BuiltVehicle:
    """One vehicle ready to run: its loop and what its stop report reads."""
    service: object
    vehicle: object
    recorder: object
    links: list
    policy: SigningPolicy
    out: Path


def build_vehicle(args, n: int, home: Home, out: Path, *, zenoh_session=None) -> BuiltVehicle:
    """Everything one vehicle needs (instance ``n``, system id n+1), opened and announced; the caller runs
    ``built.service.run()``.  ``zenoh_session``: a session shared by a fleet (cli/fleet.py), else the sink
    opens its own."""
    from ..mavlink.endpoint import MavlinkEndpoint
    from ..mavlink.transports import open_link
    from ..service.pacing import Pacer
    from ..telemetry.recorder import DEFAULT_MAX_LOG_MB, RunRecorder
    from ..service.loop import Service
    from ..service.vehicle import Vehicle

    system_id = n + 1
    max_log_mb = DEFAULT_MAX_LOG_MB if args.max_log_mb is None else args.max_log_mb
    settings = load_settings(args.config, args.gait, args.preset)
    settings = apply_params(settings, args.param, system_id)
    specs = link_specs(args, n)
    if not specs:
        raise CliError("no MAVLink link: drop --no-default-links or add --mavlink URL")
    key = load_key(args.signing_key_file)
    policy = SigningPolicy(key, timestamp=timestamp_from_unix(time.time()),
                           allow_setup_without_key=args.allow_setup_signing)
    check_run_folder(out, args.overwrite)

    links = []
    try:
        for spec in specs:
            links.append(open_link(spec))
    except CliError:
        for link in links:
            link.close()
        raise

    epoch_us = int(time.time() * 1e6)
    state_interval_us = 0
    if args.state_rate > 0:
        dt = settings.sim.simulation.dt_us
        state_interval_us = max(dt, int(round(1e6 / args.state_rate / dt)) * dt)
    try:
        recorder = RunRecorder(out, epoch_us, state_interval_us, max_log_mb)
    except OSError as exc:
        for link in links:
            link.close()
        raise CliError(f"--out {out}: cannot write the run folder: {exc.strerror or exc}") from None

    vehicle = Vehicle(settings, home, system_id)
    # Compile (or load from numba's cache) the stepping kernel now, before any link opens and
    # the pacer starts: a stale cache (after a code change) would otherwise freeze the loop.
    Simulation(settings.sim, armed=False).advance(1)
    recorder.set_on_error(lambda text: vehicle.say(Severity.ERROR, text))
    from ..mavlink.streams import DEFAULT_BUDGET_B_S
    endpoint = MavlinkEndpoint(vehicle, links, vehicle.t_us, epoch_us, record=recorder.tlog.write, signing=policy,
                               link_rate_B_s=args.mavlink_rate or DEFAULT_BUDGET_B_S)
    recorder.tlog.thin_ids = endpoint.telemetry.streamable  # the tlog's rate floor (recorder module doc)
    if args.speedup is None:
        # as fast as possible: fill datagrams across loop iterations (endpoint.flush)
        endpoint.coalesce_bytes = COALESCE_BYTES
    try:
        extra = build_extra_sinks(args, system_id, n, zenoh_session=zenoh_session)
    except CliError:
        endpoint.close()
        recorder.close()
        raise
    speed = "max" if args.speedup is None else f"{args.speedup:g}x"
    con.out(f"tiltrotor-sitl: vehicle sysid {system_id} (instance {n}), gait {settings.sim.gait}, home "
          f"{home.lat_deg:.6f},{home.lon_deg:.6f},{home.alt_m:g} m, speed {speed}, run folder {out}")
    for link in links:
        con.out(f"MAVLink {link.describe()}")
    if key is not None:
        src = f"file {args.signing_key_file}" if args.signing_key_file else f"${KEY_ENV}"
        con.out(f"MAVLink signing on (key from {src}): unsigned messages other than HEARTBEAT and RADIO_STATUS "
                f"are dropped")
    if key is None and args.allow_setup_signing:
        con.out("warning: --allow-setup-signing: the first SETUP_SIGNING from anyone who reaches a link sets the "
                "signing key")
    exposed = [s.text or f"{s.scheme}:{s.host}:{s.port}" for s in specs if not _is_loopback(s.host)]
    if exposed and key is None:
        con.out(f"warning: {', '.join(exposed)} reach beyond this machine and MAVLink signing is off: anyone on "
                f"that network can arm and fly this vehicle (give --signing-key-file or ${KEY_ENV})")
    for w in vehicle.sim.gait_check.warnings:
        con.out(f"warning: gait {settings.sim.gait}: {w}")
    duration_us = None if args.duration is None else int(round(args.duration * 1e6))
    service = Service(vehicle, endpoint, Pacer(args.speedup), recorder=recorder, extra_sinks=extra,
                      duration_us=duration_us)
    return BuiltVehicle(service, vehicle, recorder, links, policy, out)


def report_vehicle(built: BuiltVehicle, console: con.Console) -> None:
    """The stop lines of one vehicle (after its loop ended)."""
    service, vehicle, recorder, links, policy, out = (built.service, built.vehicle, built.recorder, built.links,
                                                      built.policy, built.out)
    sim_s = (vehicle.t_us - service.sim_start_us) * 1e-6
    wall_s = max(1e-9, service.wall_end - service.wall_start)
    tl = vehicle.texts
    console.final(f"tiltrotor-sitl: stopped at t = {vehicle.t_us / 1e6:.3f} s ({sim_s:.1f} s simulated in {wall_s:.2f} s, "
                  f"{sim_s / wall_s:.1f}x real time); {recorder.tlog.frames} frames in {out / 'flight.tlog'}; "
                  f"console: {console.dropped} lines dropped; STATUSTEXT: {tl.collapsed} repeats collapsed, "
                  f"{tl.suppressed} over the rate limit; tlog: {recorder.tlog.thinned} frames above "
                  f"the rate floor not recorded")
    for link in links:
        console.final(f"tiltrotor-sitl: MAVLink {link.spec.text or link.spec.scheme}: {link.stats()}")
    rebases = getattr(service.pacer, "rebases", 0)
    if rebases:
        from ..service.pacing import MAX_LAG_S
        console.final(f"tiltrotor-sitl: pacing: fell more than {MAX_LAG_S:g} s behind the wall clock {rebases} "
                      f"time{'s' if rebases != 1 else ''} and re-based (the vehicle clock did not sprint to catch up)")
    for err in recorder.errors:
        console.final(f"tiltrotor-sitl: warning: the run folder is incomplete: {err}")
    if policy.enabled or policy.counters.key_changes:
        c = policy.counters
        console.final(f"tiltrotor-sitl: signing: {c.accepted_signed} signed and {c.accepted_unsigned} unsigned "
                      f"(HEARTBEAT/RADIO_STATUS) accepted; dropped {c.dropped_unsigned} unsigned, "
                      f"{c.dropped_bad_signature} badly signed, {c.dropped_replay} replayed, {c.dropped_future} too "
                      f"far ahead; {c.key_changes} key changes, {c.key_changes_refused} refused")
