"""The streamed record (quadctl.record): readable while written and after a kill, equal to
the whole record; the streaming truth merge equal to the batch one; the plant's jitter
histogram equal to the exact percentiles to its bin."""

from __future__ import annotations

import time

import numpy as np

from plant.daemon import JITTER_BIN_S, Jitter
from quadctl.record import (
    FLUSH_ROWS,
    HEADER_BYTES,
    TRUTH_FILE,
    TruthMerge,
    TruthRecorder,
    columns_of,
    load,
    read_rows,
    with_truth,
)
from quadctl.state import VehicleState


def states(n: int, seed: int = 0, dt: float = 0.002) -> list[VehicleState]:
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((n, 12))
    return [VehicleState(k * dt, *(tuple(r[i : i + 3]) for i in range(0, 12, 3)))
            for k, r in enumerate(v)]  # fmt: skip


def test_a_streamed_record_is_readable_while_written(tmp_path):
    """Mid-flight, a reader finds the blocks written so far, whole rows in order."""
    flown = states(3 * FLUSH_ROWS + 17)
    rec = TruthRecorder()
    path = rec.stream_to(tmp_path, seed=4)
    for s in flown[: 2 * FLUSH_ROWS + 5]:
        rec.append(s)
    deadline = time.monotonic() + 5.0
    while len(read_rows(path)) < 2 * FLUSH_ROWS and time.monotonic() < deadline:
        time.sleep(0.01)  # the writer thread's turn
    so_far = load(path)
    assert len(so_far["t"]) == 2 * FLUSH_ROWS  # the 5 rows of the open block are not there
    assert np.array_equal(so_far["position"], [s.position for s in flown[: 2 * FLUSH_ROWS]])
    for s in flown[2 * FLUSH_ROWS + 5 :]:
        rec.append(s)
    rec.close()
    assert np.array_equal(load(path)["t"], [s.t for s in flown])


def test_the_whole_stream_equals_the_record_kept_in_memory(tmp_path):
    flown = states(5 * FLUSH_ROWS + 3, seed=1)
    streamed, kept = TruthRecorder(), TruthRecorder()
    streamed.stream_to(tmp_path, scenario=3)
    for s in flown:
        streamed.append(s)
        kept.append(s)
    streamed.append(flown[-1])  # a state sent again is recorded once
    streamed.close()
    got, want = load(tmp_path / TRUTH_FILE), kept.arrays()
    assert set(got) == set(want) | {"meta_scenario"} and got["meta_scenario"] == 3
    for name, column in want.items():
        assert np.array_equal(got[name], column), name
    assert len(streamed) == len(flown)


def test_a_torn_block_is_not_read(tmp_path):
    """A writer killed mid-block: the header counts only the rows written before."""
    rec = TruthRecorder()
    path = rec.stream_to(tmp_path)
    for s in states(FLUSH_ROWS):
        rec.append(s)
    rec.close()
    with open(path, "ab") as f:  # half a row more, past the header's count
        f.write(b"\0" * (rec.dtype.itemsize // 2))
    assert path.stat().st_size > HEADER_BYTES + FLUSH_ROWS * rec.dtype.itemsize
    assert len(read_rows(path)) == FLUSH_ROWS
    assert len(read_rows(path, start=FLUSH_ROWS - 3)) == 3


def test_the_streaming_merge_equals_the_batch_merge():
    rng = np.random.default_rng(2)
    controller, plant = TruthRecorder(), TruthRecorder()
    truth_states = states(2000, seed=3)
    for s in truth_states:
        if rng.random() > 0.05:  # the plant's states, a few not recorded by the controller
            controller.append(s._replace(position=tuple(np.add(s.position, 0.1))))
        if rng.random() > 0.02:  # and a few not by the plant
            plant.append(s)
    rec, truth = (
        np.frombuffer(controller._data, controller.dtype),
        np.frombuffer(plant._data, plant.dtype),
    )
    merge, pieces, leads = TruthMerge(), [], set()
    i = j = 0
    while i < len(rec) or j < len(truth):  # blocks of random sizes, the sides out of step
        a, b = int(rng.integers(0, 60)), int(rng.integers(0, 60))
        out = merge.add(rec[i : i + a] if a else None, truth[j : j + b] if b else None)
        i, j = i + a, j + b
        leads.add("controller" if i > j else "plant")
        if out is not None:
            pieces.append(out)
    assert leads == {"controller", "plant"}  # each side was ahead at times
    merged = np.concatenate([m for m, _ in pieces])
    seen = np.concatenate([s for _, s in pieces])
    want = with_truth(columns_of(rec), columns_of(truth))
    assert len(merged) == len(want["t"]) > 1800
    for name in ("t", "position", "velocity", "attitude", "rates"):
        assert np.array_equal(merged[name], want[name]), name
    assert np.array_equal(seen["position"], merged["position"] + 0.1)


def test_the_jitter_histogram_gives_the_exact_percentiles_to_its_bin():
    rng = np.random.default_rng(4)
    lateness = np.abs(rng.normal(0, 40e-6, 20_000)) + (rng.random(20_000) < 0.01) * 3e-3
    jitter = Jitter()
    for late in lateness:
        jitter.add(float(late))
    exact = np.sort(np.abs(np.diff(lateness)))
    for q in (0.5, 0.9, 0.99):
        want = exact[min(len(exact) - 1, int(q * len(exact)))]
        assert want - JITTER_BIN_S <= jitter.percentile(q) <= want, q
    assert Jitter().percentile(0.5) is None
