"""The per-step flight record: what every run writes and what metrics and plots read.

One row per control step. A record is an `.npy` file of a structured array (a field per
column, 3- and 4-wide columns as subarray fields, so `np.load(path)["position"]` is
N × 3), with the run's settings in a JSON sidecar (`record.json`). A daemon's record is
streamed: rows gather in a flat array of doubles (cheap on the hot path) and go to disk
in blocks of `FLUSH_ROWS` rows or every `FLUSH_S` seconds, written by a thread; the file's
header is rewritten after each block, so the file is readable, up to its last block,
whenever it is read — during the flight, after a stop, after a SIGKILL. Memory stays flat
however long the flight.
"""

from __future__ import annotations

import ast
import json
import queue
import struct
import threading
import time
from array import array
from collections.abc import Callable
from pathlib import Path

import numpy as np

from quadctl.state import ControlOutput, Reference, VehicleState

RECORD_FILE = "record.npy"
TRUTH_FILE = "plant.npy"
META_SUFFIX = ".json"  # record.npy's settings: record.json
FLUSH_ROWS = 256  # a streamed record goes to disk in blocks of this many rows,
FLUSH_S = 0.5  # or at least this often (wall clock)
HEADER_BYTES = 4096  # the .npy header, padded to this size so it can be rewritten in place
_MAGIC = b"\x93NUMPY\x01\x00"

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
    "saturated": 1,  # 0.0 or 1.0 in the file, bool once loaded
    "surface": 3,  # s_o (29)
    "rate_error": 3,  # ξ^e (6)
    "disturbance_outer": 3,  # Δf̂_o
    "disturbance_inner": 3,  # Δf̂_I
}
TRUTH_COLUMNS = {"t": 1, "position": 3, "velocity": 3, "attitude": 3, "rates": 3}


def row_dtype(columns: dict[str, int]) -> np.dtype:
    """The structured dtype of a row of `columns`: doubles, packed, in column order."""
    return np.dtype([(k, "<f8") if n == 1 else (k, "<f8", (n,)) for k, n in columns.items()])


def npy_header(dtype: np.dtype, rows: int) -> bytes:
    """The .npy (format 1.0) header of `rows` rows of `dtype`, padded to HEADER_BYTES."""
    fields = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
              "shape": (rows,)}  # fmt: skip
    text = repr(fields).encode("latin1")
    size = HEADER_BYTES - len(_MAGIC) - 2
    return _MAGIC + struct.pack("<H", size) + text.ljust(size - 1) + b"\n"


class ColumnFile:
    """An .npy file of rows written as they come, by a thread: `write(block)` queues the
    bytes of whole rows, the thread appends them and then rewrites the header's row count
    (so a reader never sees a row that is not all there); `close()` waits for the queue."""

    def __init__(self, path: Path, dtype: np.dtype) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.dtype, self.rows = path, dtype, 0
        self._file = open(path, "wb")  # noqa: SIM115 — the thread owns it until close()
        self._file.write(npy_header(dtype, 0))
        self._file.flush()
        self._queue: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=f"record {path.name}",
                                        daemon=True)  # fmt: skip
        self._thread.start()

    def write(self, block: bytes) -> None:
        self._queue.put(block)

    def _run(self) -> None:
        f = self._file
        while (block := self._queue.get()) is not None:
            f.write(block)
            f.flush()
            self.rows += len(block) // self.dtype.itemsize
            f.seek(0)
            f.write(npy_header(self.dtype, self.rows))
            f.flush()
            f.seek(0, 2)
        f.close()

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()


class _Table:
    """Rows of named columns: all in memory (`keep`: offline runs, saved at the end with
    `save`), or handed on block by block (the daemons: to a file with `stream_to`, and to
    `on_block`), keeping only the block not yet handed on."""

    columns: dict[str, int]
    file_name: str

    def __init__(self, keep: bool = True, on_block: Callable[[np.ndarray], None] | None = None):
        self._width = sum(self.columns.values())
        self.dtype = row_dtype(self.columns)
        self._data = array("d")
        self._keep = keep  # all rows in memory (offline); else blocks go to the file, if any
        self._on_block = on_block  # called with each block (a structured array) as it goes
        self._file: ColumnFile | None = None
        self._written = 0  # rows handed on in blocks
        self._closed = False
        self._flush_at = time.monotonic() + FLUSH_S

    def __len__(self) -> int:
        return self._written + len(self._data) // self._width

    def stream_to(self, directory: Path | str, name: str | None = None, **meta) -> Path:
        """Write the rows to DIRECTORY/NAME (default `file_name`) as they come, the
        settings `meta` to its JSON sidecar."""
        path = Path(directory) / (name or self.file_name)
        self._keep = False
        self._file = ColumnFile(path, self.dtype)
        write_meta(path, meta)
        return path

    def _add(self, row: tuple) -> None:
        self._data.extend(row)
        self._added()

    def add_row(self, row: np.ndarray) -> None:
        """A row as float64 values in the columns' order (C-contiguous)."""
        self._data.frombytes(row.tobytes())
        self._added()

    def _added(self) -> None:
        if not self._keep and (
            len(self._data) >= FLUSH_ROWS * self._width or time.monotonic() >= self._flush_at
        ):
            self.flush()

    def flush(self) -> None:
        """Hand the rows gathered so far on: to the writer thread, to `on_block`."""
        if self._keep or self._closed:
            return
        self._flush_at = time.monotonic() + FLUSH_S
        if self._data:
            block = self._data.tobytes()
            self._written += len(self._data) // self._width
            self._data = array("d")
            if self._file is not None:
                self._file.write(block)
            if self._on_block is not None:
                self._on_block(np.frombuffer(block, dtype=self.dtype))

    def close(self) -> Path | None:
        """The last block handed on, the streamed file complete on disk (its path; None
        if not streamed)."""
        if not self._closed:
            self.flush()
            self._closed = not self._keep
            if self._file is not None:
                self._file.close()
        return None if self._file is None else self._file.path

    def arrays(self) -> dict[str, np.ndarray]:
        """The columns: a streamed record's read back from its file (close it first)."""
        if self._file is not None:
            return load(self._file.path)
        table = np.frombuffer(self._data, dtype=self.dtype)
        return columns_of(table)

    def save(self, directory: Path | str, **meta) -> Path:
        """DIRECTORY/`file_name` of the rows in memory, with the settings `meta`."""
        path = Path(directory) / self.file_name
        path.parent.mkdir(parents=True, exist_ok=True)
        table = np.frombuffer(self._data, dtype=self.dtype)
        save_rows(path, table, meta)
        return path


class Recorder(_Table):
    """The controller's side: what it saw, the reference and what it commanded."""

    columns = COLUMNS
    file_name = RECORD_FILE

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


class TruthRecorder(_Table):
    """The plant's side: its true state at every state it sends (one row per step)."""

    columns = TRUTH_COLUMNS
    file_name = TRUTH_FILE

    def __init__(self, keep: bool = True) -> None:
        super().__init__(keep)
        self._last_t: float | None = None

    def append(self, state: VehicleState) -> None:
        if state.t == self._last_t:  # a state sent again: already recorded
            return
        self._last_t = state.t
        self._add((state.t, *state.position, *state.velocity, *state.attitude, *state.rates))


def write_meta(path: Path, meta: dict) -> None:
    """The JSON sidecar of the record at `path`: the run's settings."""
    values = {k: v.item() if isinstance(v, np.generic) else v for k, v in meta.items()}
    path.with_suffix(META_SUFFIX).write_text(json.dumps(values, indent=1) + "\n")


def save_rows(path: Path, table: np.ndarray, meta: dict | None = None) -> None:
    """A whole record at once: `table` (a structured array) with its sidecar."""
    with open(path, "wb") as f:
        f.write(npy_header(table.dtype, len(table)))
        f.write(np.ascontiguousarray(table).tobytes())
    if meta is not None:
        write_meta(path, meta)


def columns_of(table: np.ndarray) -> dict[str, np.ndarray]:
    """A structured array as named, contiguous columns (`saturated` as bool)."""
    out = {name: np.ascontiguousarray(table[name]) for name in table.dtype.names}
    if "saturated" in out:
        out["saturated"] = out["saturated"].astype(bool)
    return out


def read_rows(path: Path, start: int = 0, step: int = 1) -> np.ndarray:
    """The rows of a record file from row `start` up to its header's count (a streamed
    file's blocks written so far), every `step`-th; empty if the file is not there yet."""
    try:
        f = open(path, "rb")  # noqa: SIM115
    except FileNotFoundError:
        return np.zeros(0)
    with f:
        head = f.read(HEADER_BYTES)
        if len(head) < HEADER_BYTES or not head.startswith(_MAGIC):
            return np.zeros(0)
        fields = ast.literal_eval(head[10:].decode("latin1"))
        dtype = np.dtype(np.lib.format.descr_to_dtype(fields["descr"]))
        rows = fields["shape"][0] - start
        if rows <= 0:
            return np.zeros(0, dtype)
        if step > 1:  # only the pages of the rows taken are read
            table = np.memmap(f, dtype, "r", HEADER_BYTES + start * dtype.itemsize, (rows,))
            return np.array(table[::step])
        f.seek(HEADER_BYTES + start * dtype.itemsize)
        return np.frombuffer(f.read(rows * dtype.itemsize), dtype=dtype)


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


def load(path: Path | str, at_most: int | None = None) -> dict:
    """Columns of a record (a directory's record.npy, or the file named); `meta_*`
    entries hold the run's settings (from its sidecar). `at_most`: every k-th row, so that
    no more than that many are read (plots of a long flight)."""
    path = Path(path)
    if path.is_dir():
        path = path / RECORD_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no record at {path}")
    step = 1
    if at_most is not None:
        step = max(1, -(-rows_in(path) // at_most))
    out: dict = columns_of(read_rows(path, step=step))
    sidecar = path.with_suffix(META_SUFFIX)
    if sidecar.is_file():
        out.update({f"meta_{k}": v for k, v in json.loads(sidecar.read_text()).items()})
    return out


def load_columns(path: Path, names=("t", "position", "position_d")) -> dict[str, np.ndarray]:
    """Some columns of a record file, read through a memory map: a long flight's report
    without the whole record in memory."""
    table = np.load(path, mmap_mode="r")
    return {name: np.ascontiguousarray(table[name]) for name in names}


def rows_in(path: Path) -> int:
    """The rows a record file holds (its header's count)."""
    with open(path, "rb") as f:
        return ast.literal_eval(f.read(HEADER_BYTES)[10:].decode("latin1"))["shape"][0]


class Tail:
    """The rows a streamed record file gains, block by block: `read()` returns those
    written since the last read (None if none)."""

    def __init__(self, path: Path) -> None:
        self.path, self.rows = path, 0

    def read(self) -> np.ndarray | None:
        rows = read_rows(self.path, self.rows)
        if not len(rows):
            return None
        self.rows += len(rows)
        return rows


class TruthMerge:
    """`with_truth` as both records stream in: `add` the controller's and the plant's new
    rows, get the steps now matched on both sides; rows that may yet meet their match (newer
    than the other side's newest) wait for the next call."""

    def __init__(self) -> None:
        self._rec: np.ndarray | None = None
        self._truth: np.ndarray | None = None

    def add(self, rec: np.ndarray | None, truth: np.ndarray | None):
        """(merged rows: the controller's with the plant's true state in place, the
        controller's own rows of the same steps), or None if no new step matched."""
        rec, truth = _joined(self._rec, rec), _joined(self._truth, truth)
        self._rec, self._truth = rec, truth
        if rec is None or truth is None:
            return None
        rec_us = np.round(rec["t"] * 1e6).astype(np.int64)
        truth_us = np.round(truth["t"] * 1e6).astype(np.int64)
        _, i_rec, i_truth = np.intersect1d(rec_us, truth_us, return_indices=True)
        self._rec = rec[rec_us > truth_us.max()]
        self._truth = truth[truth_us > rec_us.max()]
        if not len(i_rec):
            return None
        seen = rec[i_rec]
        merged = seen.copy()
        for name in TRUTH_COLUMNS:
            merged[name] = truth[name][i_truth]
        return merged, seen


def _joined(old: np.ndarray | None, new: np.ndarray | None) -> np.ndarray | None:
    if old is None or not len(old):
        return new
    return old if new is None else np.concatenate([old, new])
