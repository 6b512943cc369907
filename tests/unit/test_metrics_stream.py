"""The metrics of a record that arrives block by block (a daemon's, as it flies) equal
the metrics of the whole record, however it is cut: to the last bit, as they are
accumulated row by row (`metrics_row`, which a compiled loop calls as it flies)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from quadctl.metrics import MetricsStream, flight_metrics
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_gains, load_vehicle

DT = 0.002


@pytest.fixture(scope="module")
def flown():
    rec = fly_offline(load_vehicle(), load_gains(), RunSettings(1, 0, 12.0)).recorder.arrays()
    return {k: v for k, v in rec.items() if isinstance(v, np.ndarray)}


def in_blocks(rec: dict, cuts) -> dict:
    stream = MetricsStream(DT)
    edges = [0, *cuts, len(rec["t"])]
    for a, b in itertools.pairwise(edges):
        stream.add({k: v[a:b] for k, v in rec.items()})
    return stream.result()


def close(a: dict, b: dict) -> bool:
    return a == b  # bit for bit


@pytest.mark.parametrize("seed", range(5))
def test_any_cut_gives_the_whole_records_metrics(flown, seed):
    whole = flight_metrics(flown, DT)
    assert whole["settle_time_s"] is not None and whole["overshoot_z"] > 0
    rng = np.random.default_rng(seed)
    cuts = sorted(set(rng.integers(1, len(flown["t"]) - 1, size=40).tolist()))
    assert close(in_blocks(flown, cuts), whole)


def test_the_cuts_that_matter(flown):
    """A block ending on the last row outside the settle threshold, the z crossing in a
    later block, a block of one row, the 10 s boundary."""
    t, whole = flown["t"], flight_metrics(flown, DT)
    settle_row = int(np.searchsorted(t, whole["settle_time_s"]))
    ez = flown["position_d"][:, 2] - flown["position"][:, 2]
    crossing = int(np.nonzero(ez / ez[0] <= 0)[0][0])
    ten = int(np.searchsorted(t, 10.0 - 1e-9))
    cuts = sorted({settle_row, crossing - 1, crossing, crossing + 1, ten, ten + 1, 5})
    assert close(in_blocks(flown, cuts), whole)


def test_a_flight_that_never_settles():
    t = np.arange(100) * DT
    rec = {"t": t, "position": np.zeros((100, 3)), "position_d": np.ones((100, 3)),
           "omega": np.full((100, 4), 500.0), "saturated": np.zeros(100, bool),
           "torque": np.zeros((100, 3))}  # fmt: skip
    assert flight_metrics(rec, DT)["settle_time_s"] is None
    assert in_blocks(rec, [50, 99])["settle_time_s"] is None


def test_a_non_finite_row_makes_the_steady_figures_nan_and_stops_nothing_else(flown):
    """A diverged flight's last row (NaN): RMS, peak and the peak motor speed NaN, the
    rest as before it."""
    rec = {k: v.copy() for k, v in flown.items()}
    rec["position"][-1] = np.nan
    rec["omega"][-1] = np.nan
    m, before = flight_metrics(rec, DT), flight_metrics({k: v[:-1] for k, v in flown.items()}, DT)
    assert all(np.isnan(m["rms_error_m"])) and all(np.isnan(m["peak_error_m"]))
    assert np.isnan(m["peak_motor_speed"])
    assert m["overshoot_z"] == before["overshoot_z"]
    assert m["motor_saturation_s"] == before["motor_saturation_s"]
