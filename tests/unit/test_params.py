"""Parameter files: shipped defaults, overrides, and errors that name the key."""

from __future__ import annotations

import pytest

from quadctl.params import ConfigError, load_gains, load_vehicle


def test_shipped_vehicle_is_table_1(vehicle):
    assert vehicle.mass == 0.47 and vehicle.arm_length == 0.225
    assert vehicle.inertia == (4.9e-3, 4.9e-3, 8.8e-3)
    assert vehicle.thrust_coefficient == 2.9e-6 and vehicle.drag_coefficient == 1.14e-7
    assert vehicle.motors.omega_max == 1100.0 and vehicle.motors.time_constant == 0.0
    assert 620 < vehicle.hover_omega < 640


@pytest.mark.parametrize("case,beta_i,beta_o", [(1, 0.01, 0.01), (2, 1.0, 1.5), (3, 1.0, 2.0)])
def test_paper_gains_are_table_2(case, beta_i, beta_o):
    g = load_gains("paper", case)
    assert (g.beta_inner, g.beta_outer) == (beta_i, beta_o)
    assert g.gamma == (5.0, 5.0, 5.0) and g.alpha1 == g.alpha2 == 5.0 and g.phi_e_gain == 1.0
    assert g.boundary_inner == g.boundary_outer == 0.0  # the literal sign


def test_tuned_gains_respect_the_robustness_conditions():
    g = load_gains("tuned")
    assert g.beta_inner > 1.0  # (26): β_I > ‖Δf_I‖ of scenarios II, III
    assert g.beta_outer > 2.0  # (36): β_o > ‖Δf_o‖ of scenario III


def _write(tmp_path, text, name="v.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "text,key",
    [
        ("mass = -1.0\n", "mass"),
        ("inertia = [4.9e-3, 0.0, 8.8e-3]\n", "inertia"),
        ("colour = 'red'\n", "colour"),
        ("mass = 'heavy'\n", "mass"),
        ("inertia = [1.0, 2.0]\n", "inertia"),
        ("rotor_spin = [1, -1, 2, -1]\n", "rotor_spin"),
        ("[motors]\nomega_max = 0.0\n", "motors.omega_max"),
        ("[motors]\nomega_min = 900.0\nomega_max = 800.0\n", "motors.omega_min"),
        ("[motors]\nrpm = 3\n", "motors.rpm"),
    ],
)
def test_bad_vehicle_values_name_the_key(tmp_path, text, key):
    with pytest.raises(ConfigError, match=rf"v\.toml: {key}:"):
        load_vehicle(_write(tmp_path, text))


def test_partial_vehicle_file_keeps_the_other_defaults(tmp_path):
    v = load_vehicle(_write(tmp_path, "mass = 0.6\n[motors]\ntime_constant = 0.02\n"))
    assert v.mass == 0.6 and v.motors.time_constant == 0.02 and v.motors.omega_max == 1100.0


def test_malformed_toml_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_vehicle(_write(tmp_path, "mass = = 1\n"))


def test_gain_file_case_override_and_errors(tmp_path):
    path = _write(tmp_path, "alpha1 = 9.0\n[case.3]\nbeta_outer = 4.0\n", "g.toml")
    assert load_gains(str(path), 3).beta_outer == 4.0
    assert load_gains(str(path), 1).beta_outer == 0.01 and load_gains(str(path), 1).alpha1 == 9.0
    bad = _write(tmp_path, "[case.3]\nbeta = 4.0\n", "h.toml")
    with pytest.raises(ConfigError, match=r"case\.3\.beta: unknown key"):
        load_gains(str(bad), 3)
    with pytest.raises(ConfigError, match="max_tilt_deg"):
        load_gains(str(_write(tmp_path, "max_tilt_deg = 95.0\n", "t.toml")))
