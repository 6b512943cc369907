"""The per-step flight record: what every run writes and what metrics and plots read.

One row per control step, appended to a flat array of doubles (cheap on the hot path,
8 bytes a value), turned into named numpy columns at the end and saved as `record.npz`.
An open-ended flight keeps its most recent `max_rows` rows (at least half of them).
"""

from __future__ import annotations

from array import array
from pathlib import Path

import numpy as np

from quadctl.control import ControlOutput
from quadctl.state import Reference, VehicleState

RECORD_FILE = "record.npz"

# column name → width
COLUMNS = {
    "t": 1,
    "position": 3,
    "position_d": 3,
    "velocity": 3,
    "velocity_d": 3,
    "attitude": 3,
    "attitude_d": 3,
    "rates": 3,
    "thrust": 1,
    "torque": 3,
    "omega": 4,
    "saturated": 1,
    "surface": 3,  # s_o (29)
    "rate_error": 3,  # ξ^e (6)
    "disturbance_outer": 3,  # Δf̂_o
    "disturbance_inner": 3,  # Δf̂_I
}


class _Table:
    """Rows of named columns in one flat array of doubles, keeping the most recent
    `max_rows` (at least half of them) when capped."""

    columns: dict[str, int]

    def __init__(self, max_rows: int | None = None) -> None:
        self._width = sum(self.columns.values())
        self._data = array("d")
        self._cap = None if max_rows is None else max_rows * self._width
        self.dropped = 0  # rows let go by the cap

    def __len__(self) -> int:
        return len(self._data) // self._width

    def _add(self, row: tuple) -> None:
        data = self._data
        data.extend(row)
        if self._cap is not None and len(data) > self._cap:
            keep = (self._cap // self._width // 2) * self._width
            self.dropped += (len(data) - keep) // self._width
            del data[: len(data) - keep]

    def arrays(self) -> dict[str, np.ndarray]:
        table = np.frombuffer(self._data, dtype=float).reshape(-1, self._width).copy()
        out, i = {}, 0
        for name, n in self.columns.items():
            out[name] = table[:, i] if n == 1 else table[:, i : i + n]
            i += n
        return out


class Recorder(_Table):
    """The controller's side: what it saw, the reference and what it commanded."""

    columns = COLUMNS

    def append(self, state: VehicleState, ref: Reference, out: ControlOutput) -> None:
        self._add(
            (
                state.t,
                *state.position,
                *ref.position,
                *state.velocity,
                *ref.velocity,
                *state.attitude,
                *out.eta_d,
                *state.rates,
                out.thrust,
                *out.torque,
                *out.omega,
                float(out.saturated),
                *out.surface,
                *out.rate_error,
                *out.disturbance_outer,
                *out.disturbance_inner,
            )
        )

    def arrays(self) -> dict[str, np.ndarray]:
        out = super().arrays()
        out["saturated"] = out["saturated"].astype(bool)
        return out

    def save(self, directory: Path | str, **meta) -> Path:
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        target = path / RECORD_FILE
        np.savez_compressed(target, **self.arrays(), **{f"meta_{k}": v for k, v in meta.items()})
        return target


TRUTH_FILE = "plant.npz"
TRUTH_COLUMNS = {"t": 1, "position": 3, "velocity": 3, "attitude": 3, "rates": 3}


class TruthRecorder(_Table):
    """The plant's side: its true state at every state it sends (one row per step)."""

    columns = TRUTH_COLUMNS

    def __init__(self, max_rows: int | None = None) -> None:
        super().__init__(max_rows)
        self._last_t: float | None = None

    def append(self, state: VehicleState) -> None:
        if state.t == self._last_t:  # a state sent again: already recorded
            return
        self._last_t = state.t
        self._add((state.t, *state.position, *state.velocity, *state.attitude, *state.rates))

    def save(self, directory: Path | str) -> Path:
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        target = path / TRUTH_FILE
        np.savez_compressed(target, **self.arrays())
        return target


def with_truth(rec: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> dict:
    """The controller's record with the plant's true state in place of what the controller
    measured, for the steps both have (matched on the µs time stamp of the MAVLink state)."""
    rec_us = np.round(rec["t"] * 1e6).astype(np.int64)
    truth_us = np.round(truth["t"] * 1e6).astype(np.int64)
    _, i_rec, i_truth = np.intersect1d(rec_us, truth_us, return_indices=True)
    merged = {
        k: v[i_rec] if isinstance(v, np.ndarray) and v.shape[:1] == rec_us.shape else v
        for k, v in rec.items()
    }
    for name in TRUTH_COLUMNS:
        merged[name] = truth[name][i_truth]
    return merged


def load(directory: Path | str) -> dict[str, np.ndarray]:
    """Columns of a saved record; `meta_*` entries hold the run's settings."""
    path = Path(directory)
    if path.is_dir():
        path = path / RECORD_FILE
    with np.load(path) as data:
        return {k: data[k] for k in data.files}
