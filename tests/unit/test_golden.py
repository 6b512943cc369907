"""The flight core against its golden fixtures (tests/golden/, recorded from the scalar
Python core before it was compiled): every law, scenarios I–III, seeds 0 and 4, the true
position and attitude within 1e-9 m and 1e-9 rad at every one of the 15,000 steps."""

from __future__ import annotations

import os
import subprocess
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


def test_the_estimator_its_check_and_the_predictor_reproduce_their_fixture():
    """Compiled, they give bit for bit what the scalar code gave (tests/golden/estimation.py):
    the estimates, the innovations, every verdict of the check, the predictions."""
    from estimation import ESTIMATION, record

    from quadctl.flight import estimator, predictor

    got = record(estimator, predictor)
    with np.load(ESTIMATION) as want:
        assert set(want.files) == set(got)
        for name in want.files:
            assert np.array_equal(got[name], want[name]), name
        assert sum(v.startswith("the accelerometer reads 0") for v in want["verdicts"]) > 0
        assert sum("implausible" in v for v in want["verdicts"]) > 0


def test_the_estimation_kernels_interpreted_give_the_same(tmp_path):
    """The same source run by the interpreter (NUMBA_DISABLE_JIT=1, a child process) gives
    the fixture too: the kernels are the code that is read, and no stale cache serves."""
    script = (
        "import sys, numpy as np; sys.path.insert(0, sys.argv[1]);"
        "from estimation import record; from quadctl.flight import estimator, predictor;"
        "np.savez(sys.argv[2], **record(estimator, predictor))"
    )
    out = tmp_path / "interpreted.npz"
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    golden_dir = str(Path(__file__).parents[1] / "golden")
    subprocess.run([sys.executable, "-c", script, golden_dir, str(out)], env=env, check=True,
                   timeout=300)  # fmt: skip
    from estimation import ESTIMATION

    with np.load(ESTIMATION) as want, np.load(out) as got:
        for name in want.files:
            assert np.array_equal(got[name], want[name]), name
