"""The disturbance observer fed forward into the ISMC (gains.disturbance_feedforward,
beyond the paper; issue 25): on a vehicle 20 % lighter than the controller assumes, with a
10 ms motor lag it does not know of, in scenario III's gusts, it brings the tracking back
to what the nominal vehicle gets; the same gains without it track many times worse."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_gains, load_vehicle

FEEDFORWARD = Path(__file__).parents[2] / "campaigns" / "gains_robust.toml"


def peak(gains, vehicle) -> float:
    """Worst-axis peak error after 10 s of a 30 s scenario III flight (seed 4)."""
    nominal = load_vehicle()
    result = fly_offline(nominal, gains, RunSettings(3, 4), plant_vehicle=vehicle,
                         observe=False)  # fmt: skip
    assert not result.diverged
    return max(result.metrics["peak_error_m"])


def test_the_feedforward_recovers_the_nominal_tracking_on_a_light_vehicle():
    nominal = load_vehicle()
    light = replace(nominal, mass=0.379, inertia=(0.0038, 0.0060, 0.0070),
                    motors=replace(nominal.motors, time_constant=0.01))  # fmt: skip
    with_it = load_gains(str(FEEDFORWARD))
    assert with_it.disturbance_feedforward == 1.0
    without = replace(with_it, disturbance_feedforward=0.0)
    on_nominal = peak(with_it, nominal)
    assert on_nominal < 0.015
    assert peak(with_it, light) < 1.5 * on_nominal
    assert peak(without, light) > 4.0 * peak(with_it, light)
