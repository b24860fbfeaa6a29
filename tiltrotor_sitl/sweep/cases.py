"""The cases of a spec: the grid crossed with the random samples, each resolved to a validated
config, with a stable id and a derived seed.

* **id**: the first 16 hex digits of sha256 over the canonical JSON of the resolved config
  and run (every field of :class:`SimConfig` and :class:`RunParams`, after the preset, the base
  and the axes), with ``simulation.seed`` left out when the sweep derives it.  The same config
  is the same case in any spec, on any machine.
* **seed** (``simulation.seed``: the sensor noise, the core's only randomness): sha256 of
  ``"<sweep seed>/<case id>"``, unless the spec sets ``simulation.seed`` itself (base or axis).
* **samples**: ``random`` draws from numpy's PCG64 seeded with the sweep seed; ``lhs`` and
  ``sobol`` from ``scipy.stats.qmc`` (scrambled, same seed).  A uniform axis maps u to
  lo + u (hi - lo), a normal axis through the normal quantile, a choice axis to value
  floor(u n).  Sobol points are balanced at powers of two (scipy warns otherwise; ours too).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.config import config_from_mapping, section_from_mapping
from ..core.gait import check_gait, resolve_gait
from ..core.params import SimConfig
from ..core.presets import preset_config
from ..errors import CliError, ConfigError, GaitError
from .spec import AXIS_KEYS, RUN_SECTION, RunParams, SpecRefusal, SweepSpec, canonical_json

SEED_KEY = "simulation.seed"


@dataclass(frozen=True)
class Case:
    case_id: str
    seed: int
    #: axis key -> value, in the spec's order (the swept inputs, one column each)
    inputs: dict[str, Any]
    config: SimConfig
    run: RunParams


def unit_samples(method: str, n: int, d: int, seed: int) -> np.ndarray:
    """(n, d) points in [0, 1)."""
    if method == "random":
        return np.random.default_rng(seed).random((n, d))
    from scipy.stats import qmc
    if method == "lhs":
        return qmc.LatinHypercube(d=d, seed=seed).random(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "balance properties ... power of 2": documented above
        return qmc.Sobol(d=d, scramble=True, seed=seed).random(n)


def _draw(dist: tuple[str, tuple[Any, ...]], u: float) -> Any:
    kind, args = dist
    if kind == "uniform":
        return args[0] + u * (args[1] - args[0])
    if kind == "normal":
        from scipy.stats import norm
        return float(norm.ppf(min(max(u, 1e-12), 1 - 1e-12), loc=args[0], scale=args[1])) if args[1] else args[0]
    return args[min(int(u * len(args)), len(args) - 1)]


def _set(mapping: dict, key: str, value: Any) -> None:
    """Set a dotted key (``plant.wind_enu_m_s[0]``) in nested tables; an element starts from
    the value already there (the base's, else the preset's default)."""
    name, _, index = key.partition("[")
    if name == "gait":
        mapping["gait"] = value
        return
    section, field = name.split(".", 1)
    table = mapping.setdefault(section, {})
    if index:
        i = int(index[:-1])
        vec = list(table.get(field, mapping["__defaults__"][name]))
        vec[i] = value
        value = vec
    table[field] = value


def _config_of(base: SimConfig, mapping: dict) -> tuple[SimConfig, RunParams]:
    tables = {k: v for k, v in mapping.items() if k not in ("run", "__defaults__")}
    run = section_from_mapping(RUN_SECTION, mapping.get("run", {}))
    return config_from_mapping(tables, base), run


def case_id_of(config: SimConfig, run: RunParams, drop_seed: bool) -> str:
    data = {"config": dataclasses.asdict(config), "run": dataclasses.asdict(run)}
    if drop_seed:
        del data["config"]["simulation"]["seed"]
    return hashlib.sha256(canonical_json(data).encode()).hexdigest()[:16]


def derived_seed(sweep_seed: int, case_id: str) -> int:
    return int(hashlib.sha256(f"{sweep_seed}/{case_id}".encode()).hexdigest()[:15], 16)


def _points(spec: SweepSpec) -> list[dict[str, Any]]:
    grid = [dict(zip((a.key for a in spec.grid), combo)) for combo in
            itertools.product(*(a.values for a in spec.grid))] if spec.grid else [{}]
    if not spec.random:
        return grid
    u = unit_samples(spec.method, spec.samples, len(spec.random), spec.seed)
    samples = [{a.key: _draw(a.dist, float(row[j])) for j, a in enumerate(spec.random)} for row in u]
    return [{**g, **s} for g in grid for s in samples]


def resolve(spec: SweepSpec) -> list[Case]:
    """Every case, validated: the first refused value is one CliError naming the spec's line
    (the axis that set it, else the base key), the key and the case's inputs."""
    refuse = SpecRefusal(spec.path, spec.text)
    try:
        base = preset_config(spec.preset)
    except (CliError, ConfigError, KeyError, ValueError) as exc:
        raise refuse("sweep.preset", str(exc).strip("'\"")) from None
    defaults = {k: v for k, v in AXIS_KEYS.items()}
    defaults.update({f"{s}.{f.name}": getattr(getattr(base, s), f.name)
                     for s in ("vehicle", "plant", "limits", "controller", "simulation")
                     for f in dataclasses.fields(getattr(base, s))})
    base_map = copy.deepcopy(spec.base)
    base_map["__defaults__"] = defaults
    seed_named = SEED_KEY in {a.key for a in spec.axes} or "seed" in spec.base.get("simulation", {})
    axis_line = {a.key.partition("[")[0]: a.line for a in spec.axes}
    gaits_checked: set = set()
    cases: dict[str, Case] = {}
    for inputs in _points(spec):
        mapping = copy.deepcopy(base_map)
        for key, value in inputs.items():
            _set(mapping, key, value)
        try:
            config, run = _config_of(base, mapping)
            interval_us = 1e6 / run.log_rate_hz
            if abs(interval_us - round(interval_us)) > 1e-6 or round(interval_us) % config.simulation.dt_us:
                raise ConfigError("run.log_rate_hz", f"must divide the physics rate {config.simulation.physics_rate_hz:g} "
                                                     f"Hz (a whole number of steps), got {run.log_rate_hz!r}")
            gait = resolve_gait(config.gait)
            check_key = (repr(config.gait), config.vehicle, config.limits)
            if check_key not in gaits_checked:
                check_gait(gait, config)
                gaits_checked.add(check_key)
        except ConfigError as exc:
            key = exc.key.split("[")[0]
            line = axis_line.get(key) or refuse.line_of(f"base.{key}")
            shown = ", ".join(f"{k} = {v!r}" for k, v in inputs.items())
            raise refuse(exc.key, f"{exc.reason} (case {shown})", line) from None
        except (GaitError, KeyError, ValueError) as exc:
            line = axis_line.get("gait") or refuse.line_of("base.gait")
            raise refuse("gait", str(exc), line) from None
        case_id = case_id_of(config, run, drop_seed=not seed_named)
        seed = config.simulation.seed
        if not seed_named:
            seed = derived_seed(spec.seed, case_id)
            config = dataclasses.replace(config, simulation=dataclasses.replace(config.simulation, seed=seed))
        cases.setdefault(case_id, Case(case_id, seed, dict(inputs), config, run))
    return list(cases.values())
