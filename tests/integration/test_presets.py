"""Shipped presets: listed, loaded, overridden, and the `paper` preset flies the
paper's scenario as the paper describes it (it tracks, the altitude dips and recovers, every input is
continuous from t = 0)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tiltrotor_sitl.analysis import metrics as analysis
from tiltrotor_sitl.cli import simulate as cli_core
from tiltrotor_sitl.core import kernel
from tiltrotor_sitl.core import presets
from tiltrotor_sitl.errors import CliError
from tiltrotor_sitl.core.params import ConfigError, SimConfig
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.core.events import CircleReference
from support.service import run_cli

#: README: `tiltrotor-sitl simulate --preset paper` gives a last-lap RMS of 10.1 cm.  The error is the
#: steady lag behind the circle's centripetal acceleration, r omega^2 / K_pp = 0.05 / 0.5 = 10 cm.
PAPER_LAST_LAP_RMS_BOUND_M = 0.11


def first_seconds(config, seconds: float):
    """The paper's circle flown for ``seconds``, logged every physics step."""
    sim = Simulation(config, reference=CircleReference(5.0, 0.1))
    res = sim.run(int(seconds * 1e6), config.simulation.dt_us)
    return res, analysis.columns_of(res.table, kernel.LOG_COLUMNS)


def rotor_speeds(cols) -> np.ndarray:
    return np.stack([cols[f"rotor{i}_rad_s"] for i in range(1, 5)])


def test_list_presets_names_each_with_its_description_and_values():
    res = run_cli("simulate", "--list-presets")
    assert res.returncode == 0, res.stderr
    for name in ("paper", "tuned"):
        assert name in presets.preset_names()
        assert any(line.startswith(f"{name}: ") for line in res.stdout.splitlines()), res.stdout
    assert "K_pp 0.5, K_dp 1" in res.stdout and "rotor lag 30 ms" in res.stdout
    assert "rotor lag none (instantaneous)" in res.stdout


def test_tuned_is_the_package_defaults():
    assert presets.load_preset("tuned").config == SimConfig()


def test_paper_preset_has_the_authors_gains_and_a_rotor_lag():
    c = presets.load_preset("paper").config
    g = c.controller
    assert g.kp_attitude_1_s2 == g.kd_attitude_1_s == (10.0, 10.0, 10.0)
    assert g.kp_z_1_s2 == g.kd_z_1_s == 10.0
    assert 0.020 <= c.plant.rotor_time_constant_s <= 0.050
    assert c.simulation.initial_rotor_speed_rad_s < c.vehicle.hover_rotor_speed_rad_s


def test_unknown_preset_is_a_config_error_naming_the_known_ones():
    with pytest.raises(ConfigError, match="known: paper, tuned"):
        presets.load_preset("papper")
    res = run_cli("simulate", "--preset", "papper", "--duration", "1")
    assert res.returncode == 2 and "unknown preset 'papper'" in res.stderr and "Traceback" not in res.stderr


def test_config_file_is_read_on_top_of_the_preset(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[controller]\nkp_xy_1_s2 = 0.7\n")
    c = cli_core._load_config(cfg, "paper")
    assert c.controller.kp_xy_1_s2 == 0.7  # the file wins
    assert c.controller.kd_xy_1_s == 1.0 and c.plant.rotor_time_constant_s == 0.03  # the rest is the preset's
    cfg.write_text("[controller]\nkp_xy_1_s2 = -1\n")
    with pytest.raises(CliError, match="kp_xy_1_s2: must be > 0"):
        cli_core._load_config(cfg, "paper")


def test_simulate_preset_paper_tracks_with_the_documented_rms(tmp_path):
    res = run_cli("simulate", "--preset", "paper", "--out", str(tmp_path), "--no-parquet")
    assert res.returncode == 0, res.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["preset"] == "paper" and s["exit_reason"] == "COMPLETED" and s["laps_complete"] == 2
    assert s["last_lap_rms_m"] <= PAPER_LAST_LAP_RMS_BOUND_M
    assert s["last_lap_rms_m"] < s["lap_rms_m"][0] / 5  # the start transient is over by the second lap
    assert s["saturated_steps"] == 0


def test_paper_inputs_are_continuous_from_t0_and_the_tuned_ones_are_not():
    c = presets.load_preset("paper").config
    _, cols = first_seconds(c, 2.0)
    w = rotor_speeds(cols)
    assert np.allclose(np.abs(w[:, 0]), c.simulation.initial_rotor_speed_rad_s)  # t = 0 is the initial speed
    # a first-order lag moves a rotor by at most (1 - e^(-h/tau)) of the command's distance, and that
    # distance is at most the saturation's span
    lim = c.limits
    h = c.simulation.dt_us * 1e-6
    bound = (lim.rotor_speed_max_rad_s - lim.rotor_speed_min_rad_s) * (1 - math.exp(-h / c.plant.rotor_time_constant_s))
    step = np.abs(np.diff(w, axis=1)).max()
    assert step <= bound, (step, bound)
    # instantaneous rotors (the tuned defaults): the first command replaces the initial speed outright
    _, tuned = first_seconds(presets.load_preset("tuned").config, 0.01)
    assert np.abs(np.diff(rotor_speeds(tuned), axis=1)).max() > 10 * step


def test_paper_altitude_dips_then_recovers():
    res, cols = first_seconds(presets.load_preset("paper").config, 10.0)
    t, z = cols["t_s"], cols["z_m"]
    assert res.exit_reason.name == "COMPLETED"
    assert z[0] == 0.0
    k = int(np.argmin(z))
    assert z[k] <= -0.005, "the rotors start below hover: the vehicle must sink first"
    assert 0.05 < t[k] < 1.0
    late = t >= 5.0
    assert np.max(np.abs(z[late])) <= 0.1 * abs(z[k]), "and climb back to the reference altitude"


def test_figures_and_run_take_a_preset_too(tmp_path):
    from tiltrotor_sitl.cli.run import load_settings

    res = run_cli("figures", "--preset", "papper", "--out", str(tmp_path / "figs"))
    assert res.returncode == 2 and "unknown preset 'papper'" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "figs").exists()  # refused before anything is written
    # run: the preset under --config, then what the service requires (ground, rotors at rest)
    s = load_settings(None, None, "paper")
    assert s.sim.controller.kp_z_1_s2 == 10.0 and s.sim.plant.rotor_time_constant_s == 0.03
    assert s.sim.plant.ground and s.sim.simulation.initial_rotor_speed_rad_s == 0.0
    with pytest.raises(CliError, match="unknown preset"):
        load_settings(None, None, "papper")
