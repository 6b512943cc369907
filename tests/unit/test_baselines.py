"""The baseline laws (issue 12): a PX4-style PID cascade and Lee et al.'s SE(3)
controller, each against a step computed by hand at a known state, hovering, tracking the
helix offline, found by the law registry from one module and one TOML."""

from __future__ import annotations

import math

import pytest

from quadctl.control.laws import law_names, make_law
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import ConfigError, load_vehicle
from quadctl.state import Reference, VehicleState

VEHICLE = load_vehicle()
LEVEL = VehicleState(0.0, (0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
AHEAD = Reference((0.1, 0.0, 1.0))  # 10 cm ahead in x, at rest, yaw 0


def test_the_law_table_names_the_baselines():
    assert law_names() == ("bsmc", "pid", "se3")
    with pytest.raises(ConfigError, match="unknown controller 'lqr'"):
        make_law("lqr", VEHICLE, None)
    with pytest.raises(ConfigError, match="preset of bsmc"):
        make_law("pid", VEHICLE, "tuned")


def test_se3_step_by_hand():
    """Level, 10 cm behind the reference: F^d = m (k_x 0.1 x̂ + g ẑ), so f = m g (R = I), b₃^d
    tilts about y by θ = atan(0.1 k_x / g), e_R = (0, −sin θ, 0) and M = (0, J_y k_R sin θ, 0)."""
    law = make_law("se3", VEHICLE, None)
    g = law.gains
    law.reset(LEVEL, AHEAD)
    out = law.step(LEVEL, AHEAD)
    theta = math.atan2(0.1 * g.k_x, VEHICLE.gravity)
    assert out.thrust == pytest.approx(VEHICLE.mass * VEHICLE.gravity, rel=1e-12)
    assert out.torque[0] == pytest.approx(0.0, abs=1e-15)
    assert out.torque[1] == pytest.approx(VEHICLE.inertia[1] * g.k_R * math.sin(theta), rel=1e-12)
    assert out.torque[2] == pytest.approx(0.0, abs=1e-15)
    assert out.eta_d[1] == pytest.approx(theta, rel=1e-12)


def test_pid_step_by_hand():
    """The first step at the same state: v^sp = 3 · 0.1, ∫e_v = e_v dt, a_x = 8 e_v +
    4 ∫e_v; the attitude error a rotation about y by θ = atan(a_x / g), ω^sp_y = 2 · 15
    sin(θ/2); τ_y = J_y (60 ω^sp_y + 10 ω^sp_y dt)."""
    law = make_law("pid", VEHICLE, None)
    dt = law.dt
    law.reset(LEVEL, AHEAD)
    out = law.step(LEVEL, AHEAD)
    e_v = 3.0 * 0.1
    a_x = 8.0 * e_v + 4.0 * e_v * dt
    theta = math.atan2(a_x, VEHICLE.gravity)
    rate = 2.0 * 15.0 * math.sin(0.5 * theta)
    assert out.thrust == pytest.approx(VEHICLE.mass * VEHICLE.gravity, rel=1e-12)
    assert out.torque[1] == pytest.approx(VEHICLE.inertia[1] * (60.0 * rate + 10.0 * rate * dt),
                                          rel=1e-9)  # fmt: skip
    assert abs(out.torque[0]) < 1e-15 and abs(out.torque[2]) < 1e-15


@pytest.mark.parametrize(
    ("name", "rms_max", "peak_max"), [("se3", 0.01, 0.02), ("pid", 0.04, 0.08)]
)
def test_each_baseline_tracks_the_helix_offline(name, rms_max, peak_max):
    """Scenario I, 30 s, worst axis: SE(3) within 1 cm RMS, 2 cm peak (4.2, 4.5 mm
    measured: no jerk feed-forward), the PID cascade within 4 cm, 8 cm (22.3, 43.9 mm: no
    model feed-forward beyond the reference's acceleration); neither diverges."""
    law = make_law(name, VEHICLE, None)
    result = fly_offline(VEHICLE, None, RunSettings(scenario=1), law=law)
    m = result.metrics
    assert not result.diverged
    assert max(m["rms_error_m"]) < rms_max and max(m["peak_error_m"]) < peak_max
    assert m["overshoot_z"] < 0.05


@pytest.mark.parametrize("name", ["se3", "pid"])
def test_each_baseline_holds_a_hover_point(name):
    """From rest on the ground, hover at 1 m: within 2 cm after 5 s, level."""
    from quadctl.model.dynamics import Quadrotor

    law = make_law(name, VEHICLE, None)
    plant = Quadrotor(VEHICLE, law.dt)
    target = Reference((0.5, -0.5, 1.0))
    law.reset(plant.state(), target)
    for _ in range(round(8.0 / law.dt)):
        out = law.step(plant.state(), target)
        plant.step(out.omega)
    s = plant.state()
    assert math.dist(s.position, target.position) < 0.02
    assert max(abs(s.attitude[0]), abs(s.attitude[1])) < 0.01
