"""Runs flown as blocks (issue 23): each run's row in a block is, string for string, the row
of the same run flown alone by `fly_offline` (every law; noise, per-run delays, dispersed
vehicles; runs that diverge in the middle of the block), whatever the block size."""

from __future__ import annotations

import pytest

from quadctl.campaign import runner
from quadctl.campaign.batch import run_setup
from quadctl.campaign.runner import _nominal, _row, _spec, fly_runs
from quadctl.offline.simulate import fly_offline

SPEC = """
[campaign]
seed = 3
runs = 8
scenario = {scenario}
duration = 11.0
gains = ["tuned", "pid", "se3"]

[dispersion.mass]
uniform = [0.3, 1.45]            # kg: the heaviest cannot follow the helix and diverge

[dispersion.inertia]
relative_uniform = 0.3

[dispersion.motor_time_constant]
uniform = [0.0, 0.02]

[dispersion.position_noise]
uniform = [0.0, 0.002]

[dispersion.state_delay]
uniform = [0.0, 0.01]            # s: 0 to 5 periods, a different delay per run
"""


def alone(spec_path: str, gains: str, index: int) -> dict[str, str]:
    """The run's row, flown by itself through fly_offline (the single-flight path)."""
    spec, nominal = _spec(spec_path), _nominal(None)
    drawn = spec.draw(index, nominal)
    law = spec.law_of(gains, nominal)
    s = run_setup(spec, nominal, drawn, law.dt)
    result = fly_offline(nominal, None, s.settings, plant_vehicle=s.vehicle, sensing=s.sensing,
                         law=law)  # fmt: skip
    return _row(spec, gains, index, drawn, result.metrics, result.diverged)


@pytest.mark.parametrize("scenario", [2, 3])
def test_a_block_gives_each_run_the_row_it_gives_alone(tmp_path, monkeypatch, scenario):
    path = tmp_path / "spec.toml"
    path.write_text(SPEC.format(scenario=scenario))
    work = [(g, i) for i in range(8) for g in ("tuned", "pid", "se3")]
    monkeypatch.setattr(runner, "BLOCK", 5)  # blocks of 5 and 3 runs per law
    rows = fly_runs(str(path), work)
    assert [(r["gains"], int(r["run"])) for r in rows] == work
    for row in rows:
        assert row == alone(str(path), row["gains"], int(row["run"]))
    diverged = [r for r in rows if r["diverged"] == "true"]
    assert diverged and len(diverged) < len(rows)  # some stopped, the blocks went on
    delays = {r["state_delay"] for r in rows}
    assert len(delays) > 2


def test_the_block_size_does_not_change_a_row(tmp_path, monkeypatch):
    path = tmp_path / "spec.toml"
    path.write_text(SPEC.format(scenario=3))
    work = [("tuned", i) for i in range(8)]
    monkeypatch.setattr(runner, "BLOCK", 1)
    one = fly_runs(str(path), work)
    monkeypatch.setattr(runner, "BLOCK", 8)
    assert fly_runs(str(path), work) == one
