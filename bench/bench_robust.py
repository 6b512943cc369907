"""Why the robust BSMC failed on light vehicles, and what the feedforward changes (issue 25).

    python bench/bench_robust.py [--runs 156,244,85,3]

Replays runs of campaigns/robustness.toml (seed 1: ±20 % mass, ±30 % inertia, a 10 ms
motor lag the controller does not know of, scenario III gusts) offline with the
disturbance observer on (it only estimates unless the gains feed it forward), and prints
from each record, per time window, the sliding-mode internals: the share of steps with a
motor at 0 rad/s or at ω_max, the RMS of the outer surface s_o (29) and of the rate error
ξ^e, the share of steps inside each boundary layer (|s_o| < ε_o, |ξ^e| < ε_I), and the
share where the observer's |Δf̂_o| exceeds β_o on some axis (the reaching condition (36)
not met). Then each run's worst-axis peak error after 10 s with the same vehicle changed
one way (no motor lag, the nominal mass, the nominal inertia), and with the feedforward
gain sets. Each run replays alone with `quadctl simulate --campaign campaigns/
robustness.toml --run I --gains FILE --json`.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from quadctl.campaign.batch import run_setup
from quadctl.campaign.runner import _nominal, _spec
from quadctl.offline.simulate import fly_offline
from quadctl.params import load_gains

CAMPAIGNS = Path(__file__).resolve().parent.parent / "campaigns"
SPEC = str(CAMPAIGNS / "robustness.toml")
BEFORE = CAMPAIGNS / "gains_robust_switching.toml"
AFTER = (CAMPAIGNS / "gains_robust.toml", CAMPAIGNS / "gains_robust_tuned_p95.toml")
WINDOWS = ((0, 1), (1, 3), (3, 10), (10, 30))


def replay(index: int, gains_file: Path, change=None):
    """The run's flight (record and metrics) under a gain file, its vehicle changed."""
    spec, nominal = _spec(SPEC), _nominal(None)
    drawn = spec.draw(index, nominal)
    gains = load_gains(str(gains_file))
    setup = run_setup(spec, nominal, drawn, 1.0 / gains.control_rate)
    vehicle = setup.vehicle if change is None else change(setup.vehicle, nominal)
    return fly_offline(nominal, gains, setup.settings, plant_vehicle=vehicle,
                       sensing=setup.sensing), vehicle  # fmt: skip


def internals(index: int) -> None:
    result, vehicle = replay(index, BEFORE)
    gains, rec = load_gains(str(BEFORE)), result.recorder.arrays()
    t, omega = rec["t"], rec["omega"]
    print(f"run {index}: mass {vehicle.mass:.3f} kg, inertia "
          f"{', '.join(f'{j * 1e3:.2f}' for j in vehicle.inertia)} g m², peak after 10 s "
          f"{1e3 * max(result.metrics['peak_error_m']):.1f} mm"
          f"{' (diverged)' if result.diverged else ''}")  # fmt: skip
    print("   window   at 0   at max   s_o rms   ξ^e rms   in ε_o   in ε_I   |Δf̂_o|>β_o")
    for a, b in WINDOWS:
        k = (t >= a) & (t < b)
        if not k.any():
            continue
        at0 = (omega[k] <= vehicle.motors.omega_min + 1e-9).any(axis=1).mean()
        atmax = (omega[k] >= vehicle.motors.omega_max - 1e-9).any(axis=1).mean()
        s, xe = rec["surface"][k], rec["rate_error"][k]
        inside_o = (np.abs(s) < gains.boundary_outer).all(axis=1).mean()
        inside_i = (np.abs(xe) < gains.boundary_inner).all(axis=1).mean()
        reaching = (np.abs(rec["disturbance_outer"][k]) > gains.beta_outer).any(axis=1).mean()
        print(f"   {a:2d}–{b:2d} s  {at0:5.0%}  {atmax:6.0%}   {np.sqrt((s**2).mean()):7.3f}"
              f"   {np.sqrt((xe**2).mean()):7.2f}   {inside_o:6.0%}   {inside_i:6.0%}"
              f"   {reaching:8.0%}")  # fmt: skip


CHANGES = {
    "no motor lag": lambda v, n: replace(v, motors=replace(v.motors, time_constant=0.0)),
    "nominal mass": lambda v, n: replace(v, mass=n.mass),
    "nominal inertia": lambda v, n: replace(v, inertia=n.inertia),
}


def ablations(index: int) -> None:
    def peak(gains_file, change=None) -> str:
        result, _ = replay(index, gains_file, change)
        text = f"{1e3 * max(result.metrics['peak_error_m']):.1f} mm"
        return text + (" (diverged)" if result.diverged else "")

    parts = [f"as drawn {peak(BEFORE)}"]
    parts += [f"{name} {peak(BEFORE, change)}" for name, change in CHANGES.items()]
    parts += [f"{f.name} {peak(f)}" for f in AFTER]
    print(f"   peak error after 10 s, {BEFORE.name}: " + "; ".join(parts))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="156,244,85,3")
    for index in (int(i) for i in parser.parse_args().runs.split(",")):
        internals(index)
        ablations(index)


if __name__ == "__main__":
    main()
