"""Flight logs that the field's tools open: MCAP (Foxglove; ROS 2's default bag format)
written after a flight, and the same channels served live over Foxglove's WebSocket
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
stamped with the plant's simulated time. The project's own numbers stay in record.npz.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from bridge.frames import euler_to_quaternion

MCAP_FILE = "flight.mcap"
WORLD, BODY = "world", "base_link"
PATH_POINTS = 1000  # /path/reference holds at most this many poses
LIVE_HZ = 30.0  # live publications per wall-clock second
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
    from foxglove.messages import Timestamp

    ns = max(0, round(t * 1e9))
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _pose(position, attitude):
    """foxglove Pose, Vector3 and Quaternion of an ENU position and ZYX Euler attitude."""
    from foxglove.messages import Pose, Quaternion, Vector3

    w, x, y, z = euler_to_quaternion(attitude)
    p = Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2]))
    q = Quaternion(x=x, y=y, z=z, w=w)
    return Pose(position=p, orientation=q), p, q


class FlightChannels:
    """The channels of one vehicle in a foxglove Context (topics under `prefix`, e.g.
    "/uav2" in a fleet's live view); `log_step` logs one control step on each."""

    def __init__(self, context, prefix: str = "", estimate: bool = False):
        import foxglove
        from foxglove.channels import FrameTransformChannel, PoseInFrameChannel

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
        from foxglove.channels import PosesInFrameChannel
        from foxglove.messages import PosesInFrame

        step = max(1, math.ceil(len(positions) / PATH_POINTS))
        poses = [_pose(p, (0.0, 0.0, 0.0))[0] for p in positions[::step]]
        channel = PosesInFrameChannel(self._prefix + "/path/reference", context=self._context)
        message = PosesInFrame(timestamp=_stamp(t), frame_id=WORLD, poses=poses)
        channel.log(message, log_time=max(0, round(t * 1e9)))

    def log_step(self, t: float, position, attitude, position_d, attitude_d, omega,
                 saturated: bool, thrust: float, torque, estimate=None) -> None:  # fmt: skip
        from foxglove.messages import FrameTransform, PoseInFrame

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
        self._json["/motors"].log(
            {"omega": [float(w) for w in omega], "saturated": bool(saturated)}, log_time=ns
        )
        self._json["/wrench"].log(
            {"thrust": float(thrust), "torque": [float(v) for v in torque]}, log_time=ns
        )
        self._json["/error"].log(
            {
                "position": [float(a - b) for a, b in zip(position_d, position, strict=True)],
                "attitude": [float(a - b) for a, b in zip(attitude_d, attitude, strict=True)],
            },
            log_time=ns,
        )


def write_mcap(directory: Path | str, rec: dict, metrics: dict | None = None,
               estimate: dict | None = None) -> Path:  # fmt: skip
    """DIRECTORY/flight.mcap of a flight's record (`quadctl.record` columns); `estimate`,
    the controller's own record, adds /pose/estimate for the steps both have."""
    import foxglove
    from foxglove.mcap import MCAPWriteOptions

    target = Path(directory) / MCAP_FILE
    context = foxglove.Context()  # its own: no other sink (a live view) sees these
    writer = foxglove.open_mcap(target, allow_overwrite=True, context=context,
                                writer_options=MCAPWriteOptions(profile=""))  # fmt: skip
    try:
        channels = FlightChannels(context, estimate=estimate is not None)
        t = rec["t"]
        seen = _matched(t, estimate) if estimate is not None else None
        if len(t):
            channels.log_path(float(t[0]), rec["position_d"])
        columns = [rec[k] for k in ("position", "attitude", "position_d", "attitude_d", "omega",
                                    "saturated", "thrust", "torque")]  # fmt: skip
        for k in range(len(t)):
            values = [c[k] for c in columns]
            guess = None if seen is None else seen[k]
            channels.log_step(float(t[k]), *values[:6], float(values[6]), values[7], guess)
        writer.write_metadata("metrics", {k: _text(v) for k, v in (metrics or {}).items()})
        meta = {k[5:]: _text(v) for k, v in rec.items() if k.startswith("meta_")}
        writer.write_metadata("run", meta)
    finally:
        writer.close()
    return target


def _matched(t: np.ndarray, estimate: dict) -> list:
    """The estimate's (position, attitude) at each of `t`'s steps (None where it has none)."""
    index = {round(s * 1e6): k for k, s in enumerate(estimate["t"])}
    out = []
    for s in t:
        k = index.get(round(s * 1e6))
        out.append(None if k is None else (estimate["position"][k], estimate["attitude"][k]))
    return out


def _text(value) -> str:
    """A metadata value (MCAP metadata is text): its JSON."""
    if isinstance(value, np.ndarray | np.generic):
        value = value.tolist()
    return json.dumps(value)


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
