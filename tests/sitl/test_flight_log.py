"""flight.mcap (quadctl.flight_log) read back with the `mcap` reader and its protobuf
decoder, and the live Foxglove view read by a WebSocket client."""

from __future__ import annotations

import itertools
import json
import struct
import subprocess

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from sitl_harness import CLI, Daemon
from websockets.sync.client import connect

from bridge.frames import euler_to_quaternion
from quadctl.cli.up import CONTROLLER_RECORD_FILE
from quadctl.flight_log import MCAP_FILE
from quadctl.record import load

PER_STEP = ("/tf", "/pose/vehicle", "/pose/reference", "/motors", "/wrench", "/error")


def read(path):
    """(topic → (schema name, count)), metadata by name, decoded messages by topic (the
    foxglove schemas by the protobuf decoder, from the schema in the file; JSON by json)."""
    protobuf = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = summary.statistics.channel_message_counts
        channels = {
            c.topic: (summary.schemas[c.schema_id].name, counts[i])
            for i, c in summary.channels.items()
        }
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        messages: dict[str, list] = {}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                decoded = protobuf.decoder_for(channel.message_encoding, schema)(message.data)
            messages.setdefault(channel.topic, []).append((message.log_time, decoded))
    return channels, metadata, messages


def poses(messages) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (s), positions and quaternions (w, x, y, z) of PoseInFrame messages."""
    t = np.array([log_time * 1e-9 for log_time, _ in messages])
    p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in messages])
    o = [m.pose.orientation for _, m in messages]
    q = np.array([[r.w, r.x, r.y, r.z] for r in o])
    return t, p, q


def quaternions(attitude: np.ndarray) -> np.ndarray:
    return np.array([euler_to_quaternion(a) for a in attitude])


def test_simulate_writes_an_mcap_equal_to_its_record(tmp_path):
    """`simulate --out`: every per-step channel holds one message per step with the
    foxglove schema named, poses equal to record.npy, the path once, the metrics as
    metadata."""
    done = subprocess.run([*CLI, "simulate", "--scenario", "3", "--duration", "2", "--out",
                           str(tmp_path), "--json"], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    rec = load(tmp_path)
    steps = len(rec["t"])
    channels, metadata, messages = read(tmp_path / MCAP_FILE)
    assert channels["/tf"] == ("foxglove.FrameTransform", steps)
    assert channels["/pose/vehicle"] == ("foxglove.PoseInFrame", steps)
    assert channels["/path/reference"][1] == 1 and "/pose/estimate" not in channels
    assert {topic: count for topic, (_, count) in channels.items() if topic in PER_STEP} == {
        topic: steps for topic in PER_STEP
    }
    t, p, q = poses(messages["/pose/vehicle"])
    assert np.allclose(t, rec["t"], atol=1e-9)
    assert np.array_equal(p, rec["position"])
    assert np.allclose(q, quaternions(rec["attitude"]), atol=1e-12)
    _, pd, _ = poses(messages["/pose/reference"])
    assert np.array_equal(pd, rec["position_d"])
    tf = messages["/tf"][steps // 2][1]
    assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "base_link")
    assert tf.translation.x == rec["position"][steps // 2][0]
    assert channels["/motors"][0] == "quadctl.Motors"
    assert np.array_equal([m["omega"] for _, m in messages["/motors"]], rec["omega"])
    metrics = json.loads(done.stdout)
    assert {k: json.loads(v) for k, v in metadata["metrics"].items()} == metrics
    assert json.loads(metadata["run"]["source"]) == "simulate"


def test_up_writes_the_truth_beside_the_estimate(tmp_path):
    """`up` (lockstep, 1 s): /pose/vehicle is the plant's truth (record.npy after the
    merge), /pose/estimate the controller's own record, step for step."""
    out = tmp_path / "up"
    done = subprocess.run([*CLI, "up", "--duration", "1", "--gcs", "none", "--json", "--out",
                           str(out)], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    truth, seen = load(out), load(out / CONTROLLER_RECORD_FILE)
    channels, _, messages = read(out / MCAP_FILE)
    assert channels["/pose/vehicle"][1] == len(truth["t"]) == 500
    _, p, _ = poses(messages["/pose/vehicle"])
    assert np.array_equal(p, truth["position"])
    te, pe, _ = poses(messages["/pose/estimate"])
    index = {round(s * 1e6): k for k, s in enumerate(seen["t"])}
    rows = [index[round(s * 1e6)] for s in te]
    assert np.array_equal(pe, seen["position"][rows])
    assert not np.array_equal(pe, p[: len(pe)])  # the estimate is not the truth


def test_the_live_view_serves_the_flight_over_websocket(tmp_path):
    """`up --realtime --foxglove 0`: a WebSocket client speaking Foxglove's protocol is
    told the channels, subscribes to /motors and /pose/vehicle and receives messages
    stamped with the plant's advancing clock while the vehicle hovers."""
    up = Daemon("up", "--realtime", "--trajectory", "hover", "--gcs", "none", "--foxglove", "0",
                "--out", str(tmp_path / "live"))  # fmt: skip
    try:
        line = up.wait_line(r"Foxglove live view on ws://127.0.0.1:(\d+)", timeout=30)
        port = int(line.group(1))
        with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                     open_timeout=5) as ws:  # fmt: skip
            channels: dict[str, dict] = {}
            for _ in range(20):  # advertised as the channels are made, in one or more
                text = ws.recv(timeout=5)
                if isinstance(text, str) and json.loads(text)["op"] == "advertise":
                    channels.update({c["topic"]: c for c in json.loads(text)["channels"]})
                if {"/tf", "/pose/vehicle", "/motors"} <= set(channels):
                    break
            assert {"/tf", "/pose/vehicle", "/motors"} <= set(channels), channels.keys()
            assert channels["/pose/vehicle"]["schemaName"] == "foxglove.PoseInFrame"
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 1, "channelId": channels["/motors"]["id"]},
                {"id": 2, "channelId": channels["/pose/vehicle"]["id"]},
            ]}))  # fmt: skip
            stamps, omegas, subscriptions = [], [], set()
            while len(stamps) < 20:
                data = ws.recv(timeout=5)
                if not isinstance(data, bytes):
                    continue
                opcode, subscription, stamp = struct.unpack_from("<BIQ", data)
                assert opcode == 1  # message data
                subscriptions.add(subscription)
                if subscription == 1:
                    stamps.append(stamp)
                    omegas.append(json.loads(data[13:])["omega"])
        assert subscriptions == {1, 2}
        assert all(b > a for a, b in itertools.pairwise(stamps))  # flying on
        assert np.all(np.abs(np.array(omegas) - 629.7) < 20.0)  # hovering: near ω_h
    finally:
        up.close()  # stopped, then every vehicle's metrics and plots
    assert (tmp_path / "live" / MCAP_FILE).is_file()  # and the log of the flight
