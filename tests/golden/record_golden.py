"""Record the golden fixtures of the flight core (issue 22) from the code as it is: every
law (bsmc, pid, se3) offline in scenarios I–III for 30 s (seeds 0 and 4; scenario I has
no disturbance, so one seed), and a lockstep SITL flight (`quadctl up`, scenario I, 10 s),
each as the true position and attitude at every step. A rewrite of the core must
reproduce them within 1e-9 m and 1e-9 rad (tests/unit/test_golden.py).

    python tests/golden/record_golden.py        # writes tests/golden/*.npz
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from quadctl.control.laws import law_names, make_law
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_vehicle
from quadctl.record import load

HERE = Path(__file__).parent
OFFLINE = HERE / "offline.npz"
SITL = HERE / "sitl_lockstep.npz"
RUNS = [(1, 0), (2, 0), (2, 4), (3, 0), (3, 4)]  # (scenario, seed)
SITL_SECONDS = 10


def key(law: str, scenario: int, seed: int) -> str:
    return f"{law}_s{scenario}_seed{seed}"


def fly(law: str, scenario: int, seed: int) -> dict[str, np.ndarray]:
    vehicle = load_vehicle()
    controller = make_law(law, vehicle, None, scenario)
    rec = fly_offline(vehicle, None, RunSettings(scenario, seed), law=controller).recorder
    return rec.arrays()


def main() -> int:
    columns = {}
    for law in law_names():
        for scenario, seed in RUNS:
            rec = fly(law, scenario, seed)
            columns[key(law, scenario, seed) + "_position"] = rec["position"]
            columns[key(law, scenario, seed) + "_attitude"] = rec["attitude"]
            print(f"{key(law, scenario, seed)}: {len(rec['t'])} steps", flush=True)
    np.savez_compressed(OFFLINE, **columns)
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([sys.executable, "-m", "quadctl", "up", "--duration", str(SITL_SECONDS),
                        "--gcs", "none", "--json", "--out", out], check=True,
                       stdout=subprocess.DEVNULL)  # fmt: skip
        rec = load(out)
        np.savez_compressed(SITL, position=rec["position"], attitude=rec["attitude"])
    print(f"wrote {OFFLINE} and {SITL}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
