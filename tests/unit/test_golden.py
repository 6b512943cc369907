"""The flight core against its golden fixtures (tests/golden/, recorded from the scalar
Python core before it was compiled): every law, scenarios I–III, seeds 0 and 4, the true
position and attitude within 1e-9 m and 1e-9 rad at every one of the 15,000 steps."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "golden"))
from record_golden import OFFLINE, RUNS, fly, key

from quadctl.control.laws import law_names

TOLERANCE = 1e-9  # m and rad


@pytest.fixture(scope="module")
def golden():
    with np.load(OFFLINE) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize("law", law_names())
@pytest.mark.parametrize(("scenario", "seed"), RUNS)
def test_the_core_flies_its_golden_flight(golden, law, scenario, seed):
    rec = fly(law, scenario, seed)
    name = key(law, scenario, seed)
    want_p, want_a = golden[f"{name}_position"], golden[f"{name}_attitude"]
    assert rec["position"].shape == want_p.shape == (15_000, 3)
    assert np.abs(rec["position"] - want_p).max() <= TOLERANCE
    assert np.abs(rec["attitude"] - want_a).max() <= TOLERANCE
