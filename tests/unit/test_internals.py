"""The sliding-mode internals (issue 12): the disturbance observer against known injected
disturbances, passive; the boundary-layer shares; the reaching conditions; the record,
the report's plot and the zenoh state carry them."""

from __future__ import annotations

import numpy as np
import pytest

from quadctl.control import CascadedController
from quadctl.model.dynamics import Quadrotor
from quadctl.offline.report import draw_report
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_gains, load_vehicle
from quadctl.trajectory import Helix

VEHICLE = load_vehicle()


def fly_with(d_outer, d_inner, gains, seconds: float = 3.0):
    """The helix flown under constant injected disturbances; the law's last output."""
    law = CascadedController(VEHICLE, gains)
    plant = Quadrotor(VEHICLE, law.dt)
    path = Helix()
    law.reset(plant.state(), path.sample(0.0))
    for _ in range(round(seconds / law.dt)):
        state = plant.state()
        out = law.step(state, path.sample(state.t))
        plant.step(out.omega, d_inner, d_outer)
    return law, out


def test_the_observer_finds_a_constant_injected_disturbance():
    d_outer, d_inner = (0.3, -0.2, 0.5), (0.1, 0.2, -0.3)
    law, out = fly_with(d_outer, d_inner, load_gains("tuned", 1))
    assert np.allclose(out.disturbance_outer, d_outer, atol=2e-3)
    assert np.allclose(out.disturbance_inner, d_inner, atol=2e-3)
    sliding = law.sliding(out)
    assert sliding["reaching_outer"] and sliding["reaching_inner"]  # 0.5 < β_o 2.5, 0.3 < 1.5
    _, stronger = fly_with((0.0, 3.0, 0.0), (0.0, 0.0, 0.0), load_gains("tuned", 1))
    assert stronger.disturbance_outer[1] == pytest.approx(3.0, abs=5e-3)
    assert not law.sliding(stronger)["reaching_outer"]  # 3 > β_o = 2.5: (36) broken


def test_the_observer_is_passive_and_the_shares_are_counted():
    """Scenario III flown with and without the observer: the same flight, bit for bit; the
    tuned gains' s_o stays inside its ε_o = 0.5 most of the time, the paper's literal sign
    (ε = 0) never is."""
    gains = load_gains("tuned", 3)
    settings = RunSettings(scenario=3, seed=2, duration=4.0)
    seen = fly_offline(VEHICLE, gains, settings).recorder.arrays()
    blind = fly_offline(VEHICLE, gains, settings, observe=False).recorder.arrays()
    assert np.array_equal(seen["position"], blind["position"])
    assert np.array_equal(seen["surface"], blind["surface"])
    assert np.any(seen["disturbance_outer"]) and not np.any(blind["disturbance_outer"])
    assert np.abs(seen["disturbance_outer"][1000:]).max() <= 2.0 + 0.3  # gusts ≤ 2 m/s²
    law, _ = fly_with((0.0,) * 3, (0.0,) * 3, gains)
    assert 0.5 < law.inside_outer.share <= 1.0
    paper, _ = fly_with((0.0,) * 3, (0.0,) * 3, load_gains("paper", 1))
    assert paper.inside_outer.share == 0.0 and paper.inside_inner.share == 0.0


def test_the_report_draws_the_internals(tmp_path):
    result = fly_offline(VEHICLE, load_gains("tuned", 3), RunSettings(scenario=3, duration=2.0))
    result.recorder.save(tmp_path, scenario=3, gains="tuned", dt=0.002, source="simulate")
    written = draw_report(tmp_path)
    assert tmp_path / "sliding.png" in written
    assert (tmp_path / "sliding.png").stat().st_size > 20_000
