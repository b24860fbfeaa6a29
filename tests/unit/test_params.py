"""Parameters: paper defaults, TOML loading, and refusals that name the key."""

import math

import pytest

from tiltrotor_sitl.core.config import config_from_mapping, load_config
from tiltrotor_sitl.core.params import (ConfigError, ControllerGains, LimitParams, PlantOptions, SimConfig,
                                        SimulationParams, VehicleParams)


def test_defaults_are_the_papers_vehicle():
    v = VehicleParams()
    assert (v.mass_kg, v.arm_length_m, v.gravity_m_s2) == (0.429, 0.1785, 9.8)
    assert v.inertia_kg_m2 == (2.237568e-3, 2.985236e-3, 4.80374e-3)
    assert (v.k_f_N_s2_rad2, v.k_m_N_m_s2_rad2) == (8.048e-6, 2.423e-7)
    p = PlantOptions()
    assert not (p.gyroscopic or p.ground) and p.rotor_time_constant_s == 0 and p.drag_N_s_m == 0
    assert SimulationParams().dt_us == 1000 and SimulationParams().initial_rotor_speed_rad_s == 300


def test_toml_file_loads_and_overrides(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('gait = "gait2"\n[vehicle]\nmass_kg = 0.5\n[limits]\nreversible_motors = true\n'
                 '[simulation]\nphysics_rate_hz = 2000\n')
    cfg = load_config(f)
    assert cfg.gait == "gait2" and cfg.vehicle.mass_kg == 0.5 and cfg.limits.reversible_motors
    assert cfg.simulation.dt_us == 500
    assert cfg.vehicle.arm_length_m == 0.1785


@pytest.mark.parametrize("data, key, reason", [
    ({"vehicle": {"mass_kg": -0.1}}, "vehicle.mass_kg", "must be > 0"),
    ({"vehicle": {"inertia_kg_m2": [1, 1, 0]}}, "vehicle.inertia_kg_m2[2]", "must be > 0"),
    ({"vehicle": {"k_f_N_s2_rad2": math.inf}}, "vehicle.k_f_N_s2_rad2", "must be finite"),
    ({"vehicle": {"spin_signs": [1, 1, 1, 2]}}, "vehicle.spin_signs", "-1 or 1"),
    ({"vehicle": {"mass": 1.0}}, "vehicle.mass", "unknown key"),
    ({"limits": {"rotor_speed_max_rad_s": 50.0}}, "limits.rotor_speed_max_rad_s", "must exceed"),
    ({"controller": {"tilt_ref_max_rad": 2.0}}, "controller.tilt_ref_max_rad", "< pi/2"),
    ({"controller": {"feedforward_velocity": 1}}, "controller.feedforward_velocity", "true or false"),
    ({"simulation": {"physics_rate_hz": 3000.0}}, "simulation.physics_rate_hz", "whole number of microseconds"),
    ({"simulation": {"seed": -1}}, "simulation.seed", "non-negative integer"),
    ({"bogus": {}}, "bogus", "unknown section"),
    ({"gait": {"path": "triangle"}}, "gait.path", "must be one of"),
    ({"gait": {"path": "circle", "half_width_rad": [0.1, 0.1]}}, "gait.half_width_rad", "unknown key"),
    ({"gait": {"period_s": -1.0}}, "gait", "period_s must be"),
    ({"plant": {"rotor_time_constant_s": 1e-4}}, "plant.rotor_time_constant_s", "at least half the physics step"),
    ({"plant": {"tilt_time_constant_s": 2e-4}, "simulation": {"physics_rate_hz": 500.0}},
     "plant.tilt_time_constant_s", "at least half the physics step (0.001 s)"),
])
def test_bad_values_are_refused_naming_key_and_reason(data, key, reason):
    with pytest.raises(ConfigError) as exc:
        config_from_mapping(data)
    assert exc.value.key == key
    assert reason in exc.value.reason


def test_dataclasses_are_frozen():
    with pytest.raises(Exception):
        VehicleParams().mass_kg = 1.0  # type: ignore[misc]
    assert ControllerGains().feedforward_acceleration is False  # the paper feeds zero
    assert LimitParams().rotor_speed_min_rad_s == 100.0 and LimitParams().rotor_speed_max_rad_s == 600.0
    assert SimConfig().gait == "gait1"


def test_a_refused_value_in_a_file_names_its_line(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('gait = "gait1"\n\n[vehicle]\narm_length_m = 0.2\nmass_kg = -1.0  # oops\n\n[plant]\nground = true\n')
    with pytest.raises(ConfigError) as exc:
        load_config(f)
    assert exc.value.key == "vehicle.mass_kg"
    assert "line 5" in str(exc.value) and str(f) in str(exc.value)
    f.write_text('[plant]\nground = true\n[controller]\nkp_attitude_1_s2 = [100, -1, 25]\n')
    with pytest.raises(ConfigError, match=r"kp_attitude_1_s2\[1\]: must be > 0, got -1.0 \(line 4\)"):
        load_config(f)
    f.write_text('[vehicle]\nmass_kg = 1.0\nmass_kg = 2.0\n')
    with pytest.raises(ConfigError, match="not valid TOML.*line 3"):
        load_config(f)
