"""The command filter's input rate-limited (gains.filter_rate_limit, beyond the paper;
issue 25): a hand-computed step, the paper's filter where the limit does not bind, and the
closed loop's demanded attitude never turning faster than the limit."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quadctl.control.command_filter import FS_U, CommandFilter
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_gains, load_vehicle

ROBUST = Path(__file__).parents[2] / "campaigns" / "gains_robust.toml"


def test_a_step_moves_the_input_by_at_most_r_dt_on_the_short_way_round():
    limited = CommandFilter(40.0, rate_limit=2.0)
    limited.reset((0.0, 0.0, 3.1))
    out = limited.step((1.0, -1.0, -3.1), 0.01)
    # 2 rad/s × 10 ms = 0.02 rad towards each target; yaw's short way from 3.1 to −3.1
    # is up through π
    assert limited.S[FS_U : FS_U + 3] == pytest.approx([0.02, -0.02, 3.12], abs=1e-15)
    plain = CommandFilter(40.0)
    plain.reset((0.0, 0.0, 3.1))
    assert out == plain.step(tuple(limited.S[FS_U : FS_U + 3]), 0.01)


def test_where_the_limit_does_not_bind_the_filter_is_the_papers():
    rng = np.random.default_rng(0)
    loose, paper = CommandFilter(40.0, rate_limit=1e9), CommandFilter(40.0)
    for target in rng.uniform(-1.0, 1.0, (200, 3)):
        assert loose.step(tuple(target), 0.002) == paper.step(tuple(target), 0.002)


def test_the_flown_attitude_demand_turns_no_faster_than_the_limit():
    """Scenario III, 30 s: the filter's output η^d (what the BSMC tracks) changes by at
    most r·dt a step (a critically damped filter fed a rate-limited input), the vehicle
    still settles and tracks within 2 cm; without the limit the demand turns faster."""
    gains = replace(load_gains(str(ROBUST)), filter_rate_limit=5.0)
    vehicle = load_vehicle()
    limited = fly_offline(vehicle, gains, RunSettings(3, 0))
    rec = limited.recorder.arrays()
    dt = np.diff(rec["t"])[:, None]
    assert np.max(np.abs(np.diff(rec["attitude_d"], axis=0)) / dt) <= 5.0 * (1 + 1e-9)
    assert not limited.diverged and max(limited.metrics["peak_error_m"]) < 0.02
    free = fly_offline(vehicle, replace(gains, filter_rate_limit=0.0), RunSettings(3, 0))
    rates = np.abs(np.diff(free.recorder.arrays()["attitude_d"], axis=0)) / dt
    assert np.max(rates) > 5.0


def test_the_shipped_robust_set_holds_a_vehicle_that_diverged_without_the_limit(tmp_path):
    """Run 511 of campaigns/compare.toml (0.467 kg, a 10 ms motor lag, scenario III): the
    attitude demand swings through the braking point at 0.8–1.0 s; without the limit the
    motors saturate, the attitude loop is lost and the vehicle diverges; with it, it passes."""
    from quadctl.campaign.runner import fly_run

    campaigns = Path(__file__).parents[2] / "campaigns"
    robust = (campaigns / "gains_robust.toml").read_text()
    assert "filter_rate_limit = 8.0" in robust
    (tmp_path / "robust.toml").write_text(robust)
    (tmp_path / "unlimited.toml").write_text(robust.replace("filter_rate_limit = 8.0", ""))
    spec = (campaigns / "compare.toml").read_text()
    start = spec.index("gains = [")
    end = spec.index("]", start) + 1
    spec = spec[:start] + 'gains = ["robust.toml", "unlimited.toml"]' + spec[end:]
    (tmp_path / "spec.toml").write_text(spec)
    held = fly_run(str(tmp_path / "spec.toml"), "robust.toml", 511)
    lost = fly_run(str(tmp_path / "spec.toml"), "unlimited.toml", 511)
    assert (held["diverged"], held["passed"]) == ("false", "true")
    assert lost["diverged"] == "true"
