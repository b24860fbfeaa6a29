"""Sweep specs: the cases a spec gives, their ids and seeds, and the refusal of bad specs (one
line naming the line and the key, exit 2, before anything runs)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tiltrotor_sitl.cli.main import main
from tiltrotor_sitl.core import kernel
from tiltrotor_sitl.core.params import SimConfig, SimulationParams
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.sweep.cases import case_id_of, resolve
from tiltrotor_sitl.sweep.runner import run_case
from tiltrotor_sitl.sweep.spec import read_spec

GOOD = """\
[sweep]
seed = 7

[base.run]
duration_s = 0.5
reference = "hover"

[base.plant]
drag_N_s_m = 0.05

[grid]
gait = ["gait1", "gait2"]
"simulation.initial_roll_rad" = {linspace = [-0.2, 0.2, 3]}
"plant.wind_enu_m_s[0]" = {range = [0.0, 2.0, 1.0]}

[random]
samples = 4
method = "lhs"
"vehicle.mass_kg" = {uniform = [0.40, 0.46]}
"controller.kp_xy_1_s2" = {normal = [4.0, 0.2]}
"""


def _write(tmp_path, text: str, name: str = "spec.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_grid_times_samples_with_every_value_applied(tmp_path):
    spec = read_spec(_write(tmp_path, GOOD))
    cases = resolve(spec)
    assert len(cases) == 2 * 3 * 3 * 4
    assert len({c.case_id for c in cases}) == len(cases)
    for c in cases:
        assert c.config.gait == c.inputs["gait"]
        assert c.config.simulation.initial_roll_rad == c.inputs["simulation.initial_roll_rad"]
        assert c.config.plant.wind_enu_m_s == (c.inputs["plant.wind_enu_m_s[0]"], 0.0, 0.0)
        assert c.config.plant.drag_N_s_m == 0.05  # the base
        assert 0.40 <= c.config.vehicle.mass_kg <= 0.46
        assert c.run.duration_s == 0.5 and c.run.reference == "hover"
        assert c.config.simulation.seed == c.seed
    masses = sorted({c.inputs["vehicle.mass_kg"] for c in cases})
    # a Latin hypercube puts one sample in each quarter of the range
    assert [int((m - 0.40) / 0.015) for m in masses] == [0, 1, 2, 3]


def test_ids_and_seeds_are_stable_and_derived(tmp_path):
    a = resolve(read_spec(_write(tmp_path, GOOD, "a.toml")))
    b = resolve(read_spec(_write(tmp_path, "# a comment changes nothing\n" + GOOD, "b.toml")))
    assert [(c.case_id, c.seed) for c in a] == [(c.case_id, c.seed) for c in b]
    reseeded = resolve(read_spec(_write(tmp_path, GOOD.replace("seed = 7", "seed = 8"), "c.toml")))
    grid_only = GOOD.split("[random]")[0]
    g7 = resolve(read_spec(_write(tmp_path, grid_only, "d.toml")))
    g8 = resolve(read_spec(_write(tmp_path, grid_only.replace("seed = 7", "seed = 8"), "e.toml")))
    # the same config is the same case (id), but the seed follows the sweep seed
    assert [c.case_id for c in g7] == [c.case_id for c in g8]
    assert all(x.seed != y.seed for x, y in zip(g7, g8))
    assert {c.case_id for c in a} != {c.case_id for c in reseeded}  # other samples, other configs
    # the id is the resolved config's: recomputed from the case it is the same
    c = a[0]
    assert case_id_of(c.config, c.run, drop_seed=True) == c.case_id


def test_initial_attitude_and_rates_reach_the_state():
    cfg = SimConfig(simulation=SimulationParams(initial_roll_rad=0.3, initial_pitch_rad=-0.2, initial_yaw_rad=1.0,
                                                initial_omega_flu_rad_s=(0.1, -0.2, 0.3)))
    sim = Simulation(cfg)
    phi, theta, psi = kernel.euler_zyx(sim.X[kernel.X_Q:kernel.X_Q + 4])
    assert (phi, theta, psi) == pytest.approx((0.3, -0.2, 1.0), abs=1e-12)
    assert tuple(sim.X[kernel.X_W:kernel.X_W + 3]) == (0.1, -0.2, 0.3)
    assert np.linalg.norm(sim.X[kernel.X_Q:kernel.X_Q + 4]) == pytest.approx(1.0)


def test_a_case_that_raises_is_a_row(tmp_path):
    case = resolve(read_spec(_write(tmp_path, GOOD)))[0]
    bad = type(case)(case.case_id, case.seed, case.inputs, None, case.run)  # no config: the run raises
    row, table = run_case(bad)
    assert row["exit_reason"] == "ERROR" and "AttributeError" in row["error"] and table is None
    row, _ = run_case(case)
    assert row["exit_reason"] == "COMPLETED" and math.isfinite(row["rms_error_m"])


BAD = [  # (replace this, with that) in GOOD -> the key and line the refusal names
    ('"vehicle.mass_kg" = {uniform', '"vehicle.mas_kg" = {uniform', "random.vehicle.mas_kg", 19),
    ("gait = [\"gait1\", \"gait2\"]", "gait = []", "grid.gait", 12),
    ("{uniform = [0.40, 0.46]}", "{uniform = [-0.40, 0.46]}", "vehicle.mass_kg", 19),
    ("drag_N_s_m = 0.05", "drag_N_s_m = -1.0", "plant.drag_N_s_m", 9),
    ("drag_N_s_m = 0.05", "dreg_N_s_m = 1.0", "plant.dreg_N_s_m", 9),
    ('"gait2"]', '"nogait"]', "gait", 12),
    ("{linspace = [-0.2, 0.2, 3]}", "{linspace = [-0.2, 2.0, 3]}", "simulation.initial_roll_rad", 13),
    ('reference = "hover"', 'reference = "square"', "run.reference", 6),
    ("[0.0, 2.0, 1.0]", "[0.0, 2.0, 0.0]", "grid.plant.wind_enu_m_s[0]", 14),
    ('"plant.wind_enu_m_s[0]"', '"plant.wind_enu_m_s[3]"', "grid.plant.wind_enu_m_s[3]", 14),
    ("samples = 4", "samples = 0", "random.samples", 17),
    ('method = "lhs"', 'method = "halton"', "random.method", 18),
    ("[sweep]", "[sweeep]", "sweeep", 1),
    ('reference = "hover"', 'reference = "hover"\nlog_rate_hz = 300.0', "run.log_rate_hz", 7),
]


@pytest.mark.parametrize("old,new,key,line", BAD)
def test_bad_specs_are_refused_naming_key_and_line(tmp_path, capsys, old, new, key, line):
    assert old in GOOD
    path = _write(tmp_path, GOOD.replace(old, new, 1))
    assert main(["sweep", str(path), "--check"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("tiltrotor-sitl sweep: error: sweep spec ")
    assert f" line {line}: " in err and key in err, err


def test_a_good_spec_checks(tmp_path, capsys):
    assert main(["sweep", str(_write(tmp_path, GOOD)), "--check"]) == 0
    assert "72 cases over 5 axes" in capsys.readouterr().out


LINES = GOOD.splitlines()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(line=st.integers(0, len(LINES) - 1), junk=st.sampled_from(["", "x", "= 1", "[", "{}", "-1", "[]", "nan",
                                                                   '"a"', "inf", "{uniform = []}", "0"]),
       mode=st.sampled_from(["replace-value", "append", "drop"]))
def test_spec_mutations_are_run_or_refused_in_one_line(tmp_path, capsys, line, junk, mode):
    lines = list(LINES)
    if mode == "replace-value" and "=" in lines[line]:
        lines[line] = lines[line].split("=", 1)[0] + "= " + junk
    elif mode == "append":
        lines[line] = lines[line] + junk
    else:
        del lines[line]
    path = _write(tmp_path, "\n".join(lines) + "\n")
    code = main(["sweep", str(path), "--check"])
    out = capsys.readouterr()
    assert code in (0, 2)
    if code == 2:
        err = out.err.strip()
        assert "\n" not in err and err.startswith("tiltrotor-sitl sweep: error: "), err
