"""The per-step flight record: what every run writes and what metrics and plots read.

One row per control step, appended as a flat tuple (cheap on the hot path), turned into
named numpy columns at the end and saved as `record.npz`.
"""

from __future__ import annotations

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


class Recorder:
    def __init__(self) -> None:
        self._rows: list[tuple] = []

    def __len__(self) -> int:
        return len(self._rows)

    def append(self, state: VehicleState, ref: Reference, out: ControlOutput) -> None:
        self._rows.append(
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

    def arrays(self) -> dict[str, np.ndarray]:
        width = sum(COLUMNS.values())
        table = np.array(self._rows, dtype=float).reshape(-1, width)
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
