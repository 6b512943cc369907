"""Flight logs that the field's tools open: MCAP (Foxglove; ROS 2's default bag format)
written as a flight flies, and the same channels served live over Foxglove's WebSocket
protocol (foxglove-sdk) while one flies.

Channels, in the world frame `world` (ENU, SPEC §1) with the vehicle as `base_link`:

| topic | schema | per step |
|---|---|---|
| /tf | foxglove.FrameTransform world → base_link | the vehicle's pose |
| /pose/vehicle | foxglove.PoseInFrame | the vehicle's pose |
| /pose/estimate | foxglove.PoseInFrame | the controller's own estimate (`up`: beside the truth) |
| /pose/reference | foxglove.PoseInFrame | p^d with the commanded attitude |
| /path/reference | foxglove.PosesInFrame | once: the whole reference path |
| /motors | quadctl.Motors (JSON): omega (rad/s, 4), saturated | the command |
| /wrench | quadctl.Wrench (JSON): thrust (N), torque (N m, 3) | the command |
| /error | quadctl.Error (JSON): position p^d − p (m, 3), attitude (rad, 3) | |

"The vehicle's pose" is the record's: in `up` the plant's truth, in `simulate` and
`controller --out` the state the controller flew on. The metrics (SPEC §3) and the run's
settings are the file's metadata (`metrics`, `run`; each value as JSON). Messages are
stamped with the plant's simulated time. The project's own numbers stay in record.npy.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

import foxglove
import msgspec
import numpy as np
from foxglove.channels import FrameTransformChannel, PoseInFrameChannel, PosesInFrameChannel
from foxglove.mcap import MCAPWriteOptions
from foxglove.messages import (
    FrameTransform,
    Pose,
    PoseInFrame,
    PosesInFrame,
    Quaternion,
    Timestamp,
    Vector3,
)

from bridge.frames import euler_to_quaternion
from quadctl.metrics import MetricsStream
from quadctl.params import LIVE_HZ
from quadctl.processes import die_with_parent, release_free_memory, run_when_idle
from quadctl.record import (
    META_SUFFIX,
    RECORD_FILE,
    TRUTH_FILE,
    ColumnFile,
    Tail,
    TruthMerge,
    columns_of,
    write_meta,
)

MCAP_FILE = "flight.mcap"
WORLD, BODY = "world", "base_link"
PATH_POINTS = 1000  # /path/reference holds at most this many poses
TOPICS = ("/tf", "/pose/vehicle", "/pose/estimate", "/pose/reference", "/path/reference",
          "/motors", "/wrench", "/error")  # fmt: skip

_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_SCHEMAS = {
    "/motors": {
        "type": "object",
        "properties": {
            "omega": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4},
            "saturated": {"type": "boolean"},
        },
    },
    "/wrench": {"type": "object", "properties": {"thrust": {"type": "number"}, "torque": _VEC3}},
    "/error": {"type": "object", "properties": {"position": _VEC3, "attitude": _VEC3}},
}


_SCHEMA_NAMES = {
    "/motors": "quadctl.Motors",
    "/wrench": "quadctl.Wrench",
    "/error": "quadctl.Error",
}


def _stamp(t: float):
    ns = max(0, round(t * 1e9))
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _pose(position, attitude):
    """foxglove Pose, Vector3 and Quaternion of an ENU position and ZYX Euler attitude."""
    w, x, y, z = euler_to_quaternion(attitude)
    p = Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2]))
    q = Quaternion(x=x, y=y, z=z, w=w)
    return Pose(position=p, orientation=q), p, q


class FlightChannels:
    """The channels of one vehicle in a foxglove Context (topics under `prefix`, e.g.
    "/uav2" in a fleet's live view); `log_step` logs one control step on each."""

    def __init__(self, context, prefix: str = "", estimate: bool = False):
        self._tf = FrameTransformChannel(prefix + "/tf", context=context)
        self._vehicle = PoseInFrameChannel(prefix + "/pose/vehicle", context=context)
        self._reference = PoseInFrameChannel(prefix + "/pose/reference", context=context)
        self._estimate = (
            PoseInFrameChannel(prefix + "/pose/estimate", context=context) if estimate else None
        )
        self._json = {
            topic: foxglove.Channel(
                prefix + topic,
                schema=foxglove.Schema(name=_SCHEMA_NAMES[topic], encoding="jsonschema",
                                       data=json.dumps(schema).encode()),
                message_encoding="json",
                context=context,
            )
            for topic, schema in _SCHEMAS.items()
        }  # fmt: skip
        self._context, self._prefix, self._body = context, prefix, prefix.strip("/") or BODY

    def log_path(self, t: float, positions: np.ndarray) -> None:
        """The reference path (at most `PATH_POINTS` poses), once."""
        step = max(1, math.ceil(len(positions) / PATH_POINTS))
        poses = [_pose(p, (0.0, 0.0, 0.0))[0] for p in positions[::step]]
        channel = PosesInFrameChannel(self._prefix + "/path/reference", context=self._context)
        message = PosesInFrame(timestamp=_stamp(t), frame_id=WORLD, poses=poses)
        channel.log(message, log_time=max(0, round(t * 1e9)))

    def log_step(self, t: float, position, attitude, position_d, attitude_d, omega,
                 saturated: bool, thrust: float, torque, estimate=None) -> None:  # fmt: skip
        stamp, ns = _stamp(t), max(0, round(t * 1e9))
        pose, p, q = _pose(position, attitude)
        self._tf.log(
            FrameTransform(timestamp=stamp, parent_frame_id=WORLD, child_frame_id=self._body,
                           translation=p, rotation=q),
            log_time=ns,
        )  # fmt: skip
        self._vehicle.log(PoseInFrame(timestamp=stamp, frame_id=WORLD, pose=pose), log_time=ns)
        reference = _pose(position_d, attitude_d)[0]
        self._reference.log(
            PoseInFrame(timestamp=stamp, frame_id=WORLD, pose=reference), log_time=ns
        )
        if self._estimate is not None and estimate is not None:
            seen = PoseInFrame(timestamp=stamp, frame_id=WORLD, pose=_pose(*estimate)[0])
            self._estimate.log(seen, log_time=ns)
        encode = msgspec.json.encode
        motors = {"omega": [float(w) for w in omega], "saturated": bool(saturated)}
        self._json["/motors"].log(encode(motors), log_time=ns)
        wrench = {"thrust": float(thrust), "torque": [float(v) for v in torque]}
        self._json["/wrench"].log(encode(wrench), log_time=ns)
        error = {
            "position": [float(a - b) for a, b in zip(position_d, position, strict=True)],
            "attitude": [float(a - b) for a, b in zip(attitude_d, attitude, strict=True)],
        }
        self._json["/error"].log(encode(error), log_time=ns)


class McapStream:
    """DIRECTORY/flight.mcap written block by block as a flight's rows come (`log`), each
    block flushed as closed chunks, so the file is readable up to its last block even if
    its writer is killed; `close` adds the reference path (at most `PATH_POINTS` poses,
    kept decimated as it grows), the metadata and the summary."""

    def __init__(self, directory: Path | str, estimate: bool = False) -> None:
        self.path = Path(directory) / MCAP_FILE
        self._context = foxglove.Context()  # its own: no other sink (a live view) sees these
        self._writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=self._context,
                                          writer_options=MCAPWriteOptions(profile=""))  # fmt: skip
        self._channels = FlightChannels(self._context, estimate=estimate)
        self._first_t: float | None = None
        self._path = np.zeros((0, 3))
        self._path_step = 1  # every _path_step-th reference position is kept
        self._path_seen = 0
        self.steps = 0

    def log(self, rec: dict, estimate: dict | None = None) -> None:
        """A block of rows (`quadctl.record` columns); `estimate`, the controller's own
        rows of the same steps, adds /pose/estimate."""
        t = rec["t"]
        if not len(t):
            return
        if self._first_t is None:
            self._first_t = float(t[0])
        self._keep_path(rec["position_d"])
        names = ("position", "attitude", "position_d", "attitude_d", "omega", "saturated",
                 "thrust", "torque")  # fmt: skip
        columns = [rec[k].tolist() for k in names]
        seen = None
        if estimate is not None:
            seen = list(zip(estimate["position"].tolist(), estimate["attitude"].tolist(),
                            strict=True))  # fmt: skip
        log_step = self._channels.log_step
        for k, s in enumerate(t.tolist()):
            log_step(s, *[c[k] for c in columns], None if seen is None else seen[k])
        self.steps += len(t)
        self._writer.flush()

    def _keep_path(self, positions: np.ndarray) -> None:
        """Every `_path_step`-th reference position, the step doubling when the kept ones
        pass 2 × PATH_POINTS: bounded memory, evenly spaced points of the whole path."""
        offset = (-self._path_seen) % self._path_step
        self._path = np.concatenate([self._path, positions[offset :: self._path_step]])
        self._path_seen += len(positions)
        while len(self._path) > 2 * PATH_POINTS:
            self._path, self._path_step = self._path[::2], self._path_step * 2

    def close(self, metrics: dict | None = None, run: dict | None = None) -> Path:
        """The path, the metrics and the run's settings (each value as JSON), the summary."""
        try:
            if self._first_t is not None:
                self._channels.log_path(self._first_t, self._path)
            metadata = {k: _text(v) for k, v in (metrics or {}).items()}
            self._writer.write_metadata("metrics", metadata)
            self._writer.write_metadata("run", {k: _text(v) for k, v in (run or {}).items()})
        finally:
            self._writer.close()
        return self.path


def write_mcap(directory: Path | str, rec: dict, metrics: dict | None = None) -> Path:
    """DIRECTORY/flight.mcap of a whole record (`quadctl.record.load`'s columns) at once."""
    stream = McapStream(directory)
    stream.log(rec)
    return stream.close(metrics, {k[5:]: v for k, v in rec.items() if k.startswith("meta_")})


def _text(value) -> str:
    """A metadata value (MCAP metadata is text): its JSON (`reports.json_text`)."""
    from quadctl.reports import json_text

    if isinstance(value, np.ndarray | np.generic):
        value = value.tolist()
    return json_text(value)


class LiveView:
    """`--foxglove PORT`: a Foxglove WebSocket server on loopback serving every vehicle's
    per-step channels (a fleet's under /uav<i>), at most `LIVE_HZ` steps a second each
    (/path/reference is in flight.mcap only)."""

    def __init__(self, port: int, host: str = "127.0.0.1"):
        import foxglove

        self._context = foxglove.Context()
        self._server = foxglove.start_server(name="quadctl", host=host, port=port,
                                             context=self._context)  # fmt: skip
        self.port = self._server.port

    def vehicle(self, prefix: str = "") -> LiveChannels:
        return LiveChannels(FlightChannels(self._context, prefix))

    def close(self) -> None:
        self._server.stop()


class LiveChannels:
    """One vehicle's live channels, published at most `LIVE_HZ` times a wall second."""

    def __init__(self, channels: FlightChannels):
        self._channels, self._next = channels, -math.inf

    def due(self, now: float) -> bool:
        return now >= self._next

    def publish(self, now: float, state, ref, out) -> None:
        """The step's state, reference (`quadctl.state.Reference`) and `ControlOutput`."""
        self._next = now + 1.0 / LIVE_HZ
        self._channels.log_step(
            state.t, state.position, state.attitude, ref.position, out.eta_d, out.omega,
            out.saturated, out.thrust, out.torque,
        )  # fmt: skip


FOLLOW_S = 1.0  # a follower reads the new blocks, and closes an MCAP chunk, this often
TRIM_POLLS = 60  # and gives the C heap's free pages back every this many polls
CATCH_UP_S = 1.0  # a follower whose poll came this much late catches up at normal priority


class FlightFollower:
    """A flight's logs written while it flies, from the records its daemons stream
    (`quadctl.record`): each `poll` reads the blocks written since the last and logs them
    to flight.mcap. With `truth` (`up`), the controller's record (`record_name`) is
    matched step by step with the plant's true states (plant.npy): the merged rows go to
    the run's record.npy and to flight.mcap, with the controller's own as /pose/estimate.
    Stopping costs one poll and the file's summary, however long the flight."""

    def __init__(self, directory: Path | str, record_name: str = RECORD_FILE,
                 truth: bool = False) -> None:  # fmt: skip
        self.directory = Path(directory)
        self._source = self.directory / record_name
        self._tail = Tail(self._source)
        self._truth = Tail(self.directory / TRUTH_FILE) if truth else None
        self._merge = TruthMerge()
        self._record: ColumnFile | None = None  # with truth: the merged record.npy
        self._mcap: McapStream | None = None
        self.metrics = MetricsStream()  # of the rows logged (the truth's, with truth)

    def poll(self) -> int:
        """Log what the records gained since the last poll; the steps logged."""
        rows = self._tail.read()
        seen = None
        if self._truth is not None:
            matched = self._merge.add(rows, self._truth.read())
            if matched is None:
                return 0
            rows, seen = matched
            if self._record is None:
                self._record = ColumnFile(self.directory / RECORD_FILE, rows.dtype)
            self._record.write(rows.tobytes())
        if rows is None:
            return 0
        if self._mcap is None:
            self._mcap = McapStream(self.directory, estimate=seen is not None)
        block = columns_of(rows)
        self._mcap.log(block, None if seen is None else columns_of(seen))
        self.metrics.add(block)
        return len(rows)

    def finish(self) -> Path | None:
        """The last blocks logged and the merged record closed (its path; with truth), once
        the daemons have stopped."""
        self.poll()
        meta = self._source.with_suffix(META_SUFFIX)
        run = json.loads(meta.read_text()) if meta.is_file() else {}
        self.metrics.dt = run.get("dt")
        if self._record is None:
            return None
        self._record.close()
        write_meta(self._record.path, run)
        return self._record.path

    def close(self, metrics: dict | None = None) -> Path | None:
        """flight.mcap with its metadata (the metrics; the run's settings from the record's
        sidecar) and summary; its path, or None if nothing was flown."""
        if self._mcap is None:
            return None
        meta = self._source.with_suffix(META_SUFFIX)
        run = json.loads(meta.read_text()) if meta.is_file() else {}
        return self._mcap.close(metrics, run)

    def follow(self, stop: threading.Event) -> threading.Thread:
        """Poll every `FOLLOW_S` in a thread until `stop` is set (then `finish`). The thread
        runs when a core is idle (`run_when_idle`): a real-time fleet's controller then
        never waits for it (20 vehicles: 64 % of the periods commanded with the followers
        at normal priority, 83 % so). A poll `CATCH_UP_S` late (the machine has had no
        idle core) is made at normal priority, so the logs never fall far behind and a
        stop never waits for a long backlog."""

        def run() -> None:
            polls, idle = 0, run_when_idle(True)
            due = time.monotonic() + FOLLOW_S
            while not stop.wait(max(0.0, due - time.monotonic())):
                late = time.monotonic() - due > CATCH_UP_S
                if late and idle:  # no idle core for a while: catch up at normal priority
                    run_when_idle(False)
                    idle = False
                elif not late and not idle:
                    idle = run_when_idle(True)
                self.poll()
                due = time.monotonic() + FOLLOW_S
                polls += 1
                if polls % TRIM_POLLS == 0:
                    release_free_memory()

        thread = threading.Thread(target=run, name=f"follow {self.directory}", daemon=True)
        thread.start()
        return thread


def main(argv: list[str] | None = None) -> int:
    """`python -m quadctl.flight_log DIR [RECORD]`: follow DIR/RECORD into DIR/flight.mcap
    until stdin ends; a JSON line on stdin is the metrics for the file's metadata. Started
    by `controller --out` so the MCAP is written beside the flight, off its process."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m quadctl.flight_log", description=main.__doc__)
    p.add_argument("dir")
    p.add_argument("record", nargs="?", default=RECORD_FILE)
    args = p.parse_args(argv)
    die_with_parent()
    for sig in (signal.SIGINT, signal.SIGTERM):  # it ends when its parent closes stdin
        signal.signal(sig, signal.SIG_IGN)
    follower, stop, metrics = FlightFollower(args.dir, args.record), threading.Event(), {}
    thread = follower.follow(stop)
    for line in sys.stdin:
        if line.strip():
            metrics = json.loads(line)
    stop.set()
    thread.join()
    follower.finish()
    follower.close(metrics)
    return 0


if __name__ == "__main__":
    sys.exit(main())
