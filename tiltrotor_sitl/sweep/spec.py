"""A sweep spec (TOML): what to vary, over which values, on top of which base config.

```toml
[sweep]
seed = 1              # the sweep seed: random samples, and every case's derived seed
preset = "paper"      # optional: the base is this preset (default: the package defaults)
batch_size = 8        # optional: cases per Dask task (default: chosen from the cluster size)

[base]                # a config file's tables (read as --config would) plus [base.run]
run.duration_s = 20.0
plant.drag_N_s_m = 0.05

[grid]                # the full grid: every combination of these axes
gait = ["gait1", "gait2"]
"simulation.initial_roll_rad" = {linspace = [-0.6, 0.6, 5]}
"plant.wind_enu_m_s[0]" = {range = [0.0, 4.0, 2.0]}    # start, stop (inclusive), step

[random]              # N samples; with a [grid] too, every grid point is crossed with them
samples = 16
method = "sobol"      # random (independent), lhs (Latin hypercube) or sobol (scipy.stats.qmc)
"vehicle.mass_kg" = {uniform = [0.40, 0.46]}
"controller.kp_xy_1_s2" = {normal = [4.0, 0.4]}
"gait" = {choice = ["gait1", "gait3"]}
```

An axis is any configuration key by its dotted TOML path: ``section.key`` of the core tables
(``vehicle``, ``plant``, ``limits``, ``controller``, ``simulation``), one element of a vector
key (``plant.wind_enu_m_s[0]``), ``gait`` (a built-in gait name), or ``run.duration_s`` /
``run.reference`` / ``run.log_rate_hz`` (:class:`RunParams`, what ``simulate`` takes as flags).
Everything refused here (an unknown key, an empty axis, a malformed axis, a value the config
refuses in any case) is one :class:`~tiltrotor_sitl.errors.CliError` naming the file, the line
and the key, raised before anything runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.config import CORE_SECTIONS, Section, read_toml
from ..core.params import SimConfig, _positive
from ..core.scenario import ReferenceKind
from ..errors import CliError, ConfigError, ConfigFileError

#: a sweep holds at most this many cases (each is validated up front, ~0.7 ms a case on a loaded
#: 2-core machine: 200 000 take about two minutes before the first runs)
MAX_CASES = 200_000
#: an axis given as a range or linspace has at most this many values
MAX_AXIS_VALUES = 10_000
#: the longest case (simulated seconds): the state table of one case is held in memory
MAX_DURATION_S = 3600.0
SAMPLING_METHODS = ("random", "lhs", "sobol")
TOP_TABLES = ("sweep", "base", "grid", "random")
SWEEP_KEYS = ("seed", "preset", "batch_size")


@dataclass(frozen=True)
class RunParams:
    """The run of one case, what ``simulate`` takes as flags: ``[base.run]`` or ``run.*`` axes."""

    duration_s: float = 20.0
    reference: str = ReferenceKind.CIRCLE.value
    log_rate_hz: float = 50.0

    def __post_init__(self) -> None:
        d = _positive("run.duration_s", self.duration_s)
        if d > MAX_DURATION_S:
            raise ConfigError("run.duration_s", f"must be at most {MAX_DURATION_S:g} s, got {d!r}")
        if self.reference not in {k.value for k in ReferenceKind}:
            raise ConfigError("run.reference", f"must be one of {', '.join(k.value for k in ReferenceKind)}, "
                                               f"got {self.reference!r}")
        _positive("run.log_rate_hz", self.log_rate_hz)


RUN_SECTION = Section("run", RunParams)


@dataclass(frozen=True)
class Axis:
    """One swept key: ``values`` for a grid axis, ``dist`` (kind, params) for a random one."""

    key: str
    line: int | None
    values: tuple[Any, ...] = ()
    dist: tuple[str, tuple[Any, ...]] | None = None


@dataclass(frozen=True)
class SweepSpec:
    path: str
    text: str
    seed: int
    preset: str | None
    batch_size: int | None
    base: dict
    grid: tuple[Axis, ...]
    random: tuple[Axis, ...]
    samples: int
    method: str
    #: sha256 of the parsed spec (canonical JSON): a folder holds the results of one spec
    digest: str

    @property
    def axes(self) -> tuple[Axis, ...]:
        return self.grid + self.random


def canonical_json(value: Any) -> str:
    """Sorted keys, no spaces, tuples as lists, inf as Infinity: the same text for the same value."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def key_lines(text: str) -> dict[str, int]:
    """The 1-based line of every ``table.key`` assigned in a TOML text (quoted keys unquoted),
    and of every ``[table]`` header: refusals name the line."""
    lines: dict[str, int] = {}
    table = ""
    for n, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        if s.startswith("[") and not s.startswith("[["):
            table = s[1:].split("]", 1)[0].strip()
            lines.setdefault(table, n)
            continue
        if "=" not in s:
            continue
        name = s.split("=", 1)[0].strip()
        name = name[1:-1] if len(name) > 1 and name[0] == name[-1] and name[0] in "\"'" else name
        lines.setdefault(f"{table}.{name}" if table else name, n)
    return lines


class SpecRefusal:
    """Builds the one-line refusals of one spec file."""

    def __init__(self, path: str, text: str):
        self.path, self.lines = path, key_lines(text)

    def line_of(self, dotted: str) -> int | None:
        parts = dotted.split(".")
        while parts:  # the key, else the nearest table that holds it
            line = self.lines.get(".".join(parts))
            if line:
                return line
            parts.pop()
        return None

    def __call__(self, where: str, reason: str, line: int | None = None) -> CliError:
        line = line or self.line_of(where)
        return CliError(f"sweep spec {self.path}{f' line {line}' if line else ''}: {where}: {reason}")


def _axis_keys() -> dict[str, dict[str, Any]]:
    """Every settable key and its default (the dataclasses say which keys exist)."""
    base = SimConfig()
    keys = {f"{s}.{f.name}": getattr(getattr(base, s), f.name)
            for s in CORE_SECTIONS for f in dataclasses.fields(CORE_SECTIONS[s])}
    keys.update({f"run.{f.name}": f.default for f in dataclasses.fields(RunParams)})
    keys["gait"] = base.gait
    return keys


AXIS_KEYS = _axis_keys()


def check_axis_key(key: str) -> str | None:
    """None if ``key`` names a settable key (or one element of a vector key); else why not."""
    name, _, index = key.partition("[")
    if name not in AXIS_KEYS:
        return "unknown key (an axis is section.key of vehicle, plant, limits, controller, simulation, run, or gait)"
    if index:
        default = AXIS_KEYS[name]
        if not index.endswith("]") or not index[:-1].isdigit():
            return "an element is named key[i], i a non-negative integer"
        if not isinstance(default, tuple) or int(index[:-1]) >= len(default):
            return f"{name} is not a vector with an element {index[:-1]}"
    return None


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _grid_values(key: str, raw: Any, refuse: SpecRefusal, where: str) -> tuple[Any, ...]:
    if isinstance(raw, list):
        values = tuple(raw)
    elif isinstance(raw, dict) and len(raw) == 1 and next(iter(raw)) in ("linspace", "range"):
        kind, args = next(iter(raw.items()))
        if not (isinstance(args, list) and len(args) == 3 and all(_number(a) for a in args)):
            raise refuse(where, f"{kind} takes [start, stop, {'count' if kind == 'linspace' else 'step'}], got {args!r}")
        lo, hi, third = args
        if kind == "linspace":
            if not (isinstance(third, int) and 1 <= third <= MAX_AXIS_VALUES):
                raise refuse(where, f"linspace count must be an integer in 1..{MAX_AXIS_VALUES}, got {third!r}")
            values = tuple(lo + (hi - lo) * i / (third - 1) for i in range(third)) if third > 1 else (float(lo),)
        else:
            if third <= 0 or hi < lo:
                raise refuse(where, f"range needs step > 0 and stop >= start, got {args!r}")
            count = math.floor((hi - lo) / third + 1e-9) + 1
            if count > MAX_AXIS_VALUES:
                raise refuse(where, f"range gives {count} values, more than the {MAX_AXIS_VALUES} allowed")
            values = tuple(lo + i * third for i in range(count))
    else:
        raise refuse(where, f"a grid axis is a list, {{linspace = [lo, hi, n]}} or {{range = [start, stop, step]}}, "
                            f"got {raw!r}")
    if not values:
        raise refuse(where, "empty axis (no values)")
    return values


def _distribution(raw: Any, refuse: SpecRefusal, where: str) -> tuple[str, tuple[Any, ...]]:
    if not (isinstance(raw, dict) and len(raw) == 1 and next(iter(raw)) in ("uniform", "normal", "choice")):
        raise refuse(where, f"a random axis is {{uniform = [lo, hi]}}, {{normal = [mean, std]}} or "
                            f"{{choice = [v1, v2, ...]}}, got {raw!r}")
    kind, args = next(iter(raw.items()))
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise refuse(where, "empty axis (choice has no values)" if args == [] else f"choice takes a list, got {args!r}")
        return kind, tuple(args)
    if not (isinstance(args, list) and len(args) == 2 and all(_number(a) for a in args)):
        raise refuse(where, f"{kind} takes two finite numbers, got {args!r}")
    if kind == "uniform" and args[1] < args[0]:
        raise refuse(where, f"uniform needs lo <= hi, got {args!r}")
    if kind == "normal" and args[1] < 0:
        raise refuse(where, f"normal needs std >= 0, got {args!r}")
    return kind, (float(args[0]), float(args[1]))


def _int_field(table: dict, key: str, where: str, refuse: SpecRefusal, lo: int, hi: int) -> int | None:
    v = table.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise refuse(where, f"must be an integer in {lo}..{hi}, got {v!r}")
    return v


def read_spec(path: str | Path) -> SweepSpec:
    """Parse and check a spec file's shape (the cases are checked by :func:`.cases.resolve`)."""
    try:
        text, data = read_toml(path, "sweep spec")
    except ConfigFileError as exc:
        raise CliError(str(exc)) from None
    refuse = SpecRefusal(str(path), text)
    for table in data:
        if table not in TOP_TABLES:
            raise refuse(table, f"unknown table (known: {', '.join(TOP_TABLES)})")
    for table in TOP_TABLES:
        if not isinstance(data.get(table, {}), dict):
            raise refuse(table, "must be a table")
    sweep = data.get("sweep", {})
    for key in sweep:
        if key not in SWEEP_KEYS:
            raise refuse(f"sweep.{key}", f"unknown key (known: {', '.join(SWEEP_KEYS)})")
    seed = _int_field(sweep, "seed", "sweep.seed", refuse, 0, 2**63 - 1) or 0
    batch = _int_field(sweep, "batch_size", "sweep.batch_size", refuse, 1, 10_000)
    preset = sweep.get("preset")
    if preset is not None and not isinstance(preset, str):
        raise refuse("sweep.preset", f"must be a preset name, got {preset!r}")

    def axes_of(table: str, build) -> tuple[Axis, ...]:
        out = []
        for key, raw in data.get(table, {}).items():
            if table == "random" and key in ("samples", "method"):
                continue
            where = f"{table}.{key}"
            why = check_axis_key(key)
            if why:
                raise refuse(where, why)
            out.append(build(key, raw, where))
        return tuple(out)

    grid = axes_of("grid", lambda k, raw, w: Axis(k, refuse.line_of(w), values=_grid_values(k, raw, refuse, w)))
    rand = axes_of("random", lambda k, raw, w: Axis(k, refuse.line_of(w), dist=_distribution(raw, refuse, w)))
    keys = [a.key for a in grid + rand]
    for k in keys:
        if keys.count(k) > 1:
            raise refuse(f"random.{k}", "swept twice (in [grid] and [random])")
    rtable = data.get("random", {})
    samples = _int_field(rtable, "samples", "random.samples", refuse, 1, MAX_CASES) or 0
    if rand and not samples:
        raise refuse("random.samples", "random axes need samples = N (N >= 1)", refuse.line_of("random"))
    if samples and not rand:
        raise refuse("random.samples", "samples without a random axis")
    method = rtable.get("method", "random")
    if method not in SAMPLING_METHODS:
        raise refuse("random.method", f"must be one of {', '.join(SAMPLING_METHODS)}, got {method!r}")
    if not keys:
        raise refuse("grid", "no axis: give a [grid] or a [random] table with at least one key", 1)
    n = math.prod(len(a.values) for a in grid) * (samples or 1)
    if n > MAX_CASES:
        raise refuse("grid", f"{n} cases, more than the {MAX_CASES} a sweep holds")
    digest = hashlib.sha256(canonical_json(data).encode()).hexdigest()
    return SweepSpec(str(path), text, seed, preset, batch, data.get("base", {}), grid, rand, samples, method, digest)
