"""A lockstep SITL flight (`quadctl up`, scenario I, 10 s: plant and controller as
processes over MAVLink) against its golden fixture, within 1e-9 m and 1e-9 rad."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parents[1] / "golden"))
from record_golden import SITL, SITL_SECONDS
from sitl_harness import CLI

from quadctl.record import load


def test_a_lockstep_flight_flies_its_golden_record(tmp_path):
    done = subprocess.run([*CLI, "up", "--duration", str(SITL_SECONDS), "--gcs", "none",
                           "--json", "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=180)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    rec = load(tmp_path)
    with np.load(SITL) as golden:
        assert rec["position"].shape == golden["position"].shape
        assert np.abs(rec["position"] - golden["position"]).max() <= 1e-9
        assert np.abs(rec["attitude"] - golden["attitude"]).max() <= 1e-9
