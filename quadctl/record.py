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
}


WIDTH = sum(COLUMNS.values())


class Recorder:
    def __init__(self, max_rows: int | None = None) -> None:
        self._data = array("d")
        self._cap = None if max_rows is None else max_rows * WIDTH
        self.dropped = 0  # rows let go by the cap

    def __len__(self) -> int:
        return len(self._data) // WIDTH

    def append(self, state: VehicleState, ref: Reference, out: ControlOutput) -> None:
        data = self._data
        data.extend(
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
            )
        )
        if self._cap is not None and len(data) > self._cap:
            keep = (self._cap // WIDTH // 2) * WIDTH
            self.dropped += (len(data) - keep) // WIDTH
            del data[: len(data) - keep]

    def arrays(self) -> dict[str, np.ndarray]:
        table = np.frombuffer(self._data, dtype=float).reshape(-1, WIDTH).copy()
        out, i = {}, 0
        for name, n in COLUMNS.items():
            out[name] = table[:, i] if n == 1 else table[:, i : i + n]
            i += n
        out["saturated"] = out["saturated"].astype(bool)
        return out

    def save(self, directory: Path | str, **meta) -> Path:
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        target = path / RECORD_FILE
        np.savez_compressed(target, **self.arrays(), **{f"meta_{k}": v for k, v in meta.items()})
        return target


def load(directory: Path | str) -> dict[str, np.ndarray]:
    """Columns of a saved record; `meta_*` entries hold the run's settings."""
    path = Path(directory)
    if path.is_dir():
        path = path / RECORD_FILE
    with np.load(path) as data:
        return {k: data[k] for k in data.files}
