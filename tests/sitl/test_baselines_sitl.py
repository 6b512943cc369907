"""The baseline laws (PID, SE(3)) flown over MAVLink by the real daemons."""

from __future__ import annotations

import json
import subprocess

import pytest
from sitl_harness import CLI


@pytest.mark.parametrize(("name", "rms_max"), [("se3", 0.01), ("pid", 0.04)])
def test_each_baseline_flies_over_mavlink(tmp_path, name, rms_max):
    """`up --controller NAME` (lockstep, plant and controller as processes): the helix's
    first 12 s flown as offline (se3 4.2 mm, pid 15.7 mm worst-axis RMS after 10 s)."""
    done = subprocess.run(
        [*CLI, "up", "--controller", name, "--duration", "12", "--gcs", "none", "--json",
         "--out", str(tmp_path)], capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    m = json.loads(done.stdout)
    assert max(m["rms_error_m"]) < rms_max and m["settle_time_s"] < 1.5
    assert f"law {name}" in done.stderr  # the controller says which law flies
