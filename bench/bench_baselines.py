"""The laws side by side (issue 12): the paper's BSMC/ISMC (tuned gains, and the paper's
own), the PX4-style PID cascade and the SE(3) controller with their shipped gains, then
each law with the gains `quadctl tune` found for it, on scenarios I–III with the same
seed, 30 s offline.

    python bench/bench_baselines.py [--seed 0]

Per law and scenario: settle time, z overshoot, RMS and peak error (worst axis, after
10 s), time at a motor limit, ∫‖τ‖ dt, ∫u_th dt and the chattering (RMS of the torque
above 5 Hz). The robustness under dispersions: `quadctl campaign campaigns/compare.toml`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from quadctl.control.laws import make_law
from quadctl.metrics import effort_metrics
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_vehicle

CAMPAIGNS = Path(__file__).parents[1] / "campaigns"
# (law, gains, label): the shipped gains, then each law tuned by the same search (quadctl
# tune: campaigns/robustness.toml, tune_pid.toml, tune_se3.toml)
LAWS = (
    ("bsmc", "tuned", "bsmc (tuned)"),
    ("bsmc", "paper", "bsmc (paper)"),
    ("pid", None, "pid"),
    ("se3", None, "se3"),
    ("bsmc", str(CAMPAIGNS / "gains_robust.toml"), "bsmc, robust (feedforward)"),
    ("pid", str(CAMPAIGNS / "gains_pid_tuned.toml"), "pid, tune's result"),
    ("se3", str(CAMPAIGNS / "gains_se3_tuned.toml"), "se3, tune's result"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    vehicle = load_vehicle()
    print("| law | scenario | settle s | overshoot z | RMS mm | peak mm | at limit s | "
          "∫‖τ‖ N m s | ∫u_th N s | chattering N m |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, gains, label in LAWS:
        for scenario in (1, 2, 3):
            law = make_law(name, vehicle, gains, scenario)
            result = fly_offline(vehicle, None, RunSettings(scenario, args.seed), law=law)
            m = result.metrics
            e = effort_metrics(result.recorder.arrays(), law.dt)
            settle = "never" if m["settle_time_s"] is None else f"{m['settle_time_s']:.2f}"
            if result.diverged:
                t = len(result.recorder) * law.dt
                print(f"| {label} | {'I' * scenario} | diverged at t = {t:.1f} s |" + " |" * 7)
                continue
            print(
                f"| {label} | {'I' * scenario} | {settle} | {100 * m['overshoot_z']:.1f} % | "
                f"{1e3 * max(m['rms_error_m']):.2f} | {1e3 * max(m['peak_error_m']):.2f} | "
                f"{m['motor_saturation_s']:.2f} | {e['torque_effort_Nms']:.3f} | "
                f"{e['thrust_effort_Ns']:.1f} | {e['chattering_Nm']:.5f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
