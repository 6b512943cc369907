"""Security (issue 9) with the real daemons: signed MAVLink on the plant and GCS links,
MAVProxy as a signing ground station, a zenoh router with TLS, passwords and ACL from
`quadctl secure init`, and `up --secure`."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh
from pymavlink import mavutil
from sitl_harness import CLI, Client, Listener, free_tcp_port, free_udp_port, start_plant

from bridge import mavlink as wire
from bridge import schemas
from bridge.frames import LocalTangentPlane
from bridge.signing import Signer, load_key
from bridge.zenoh_link import make_config
from quadctl.record import TRUTH_FILE, load
from quadctl.state import VehicleState

PASSPHRASE = "horse-battery-staple-7"  # one word: MAVProxy's `signing key` takes one


@pytest.fixture
def key(tmp_path):
    path = tmp_path / "mavlink.key"
    path.write_text(PASSPHRASE + "\n")
    os.chmod(path, 0o600)
    return str(path)


def controller(daemons, port, *args, gcs="none"):
    return daemons(
        "controller", "--plant", f"udpout:127.0.0.1:{port}", "--gcs", gcs, "--no-zenoh", *args
    )


def lockstep_flight(daemons, out, *signing, seconds="4"):
    port = free_udp_port()
    plant = start_plant(daemons, port, "--duration", seconds, "--out", str(out), *signing)
    ctrl = controller(daemons, port, "--trajectory", "helix", "--duration", seconds, *signing)
    assert plant.finish(timeout=60)[0] == 0, plant.lines
    assert ctrl.finish(timeout=30)[0] == 0, ctrl.lines
    return plant, ctrl, load(out / TRUTH_FILE)


# --- MAVLink signing ----------------------------------------------------------------------------


def test_a_signed_lockstep_flight_is_the_unsigned_one(daemons, tmp_path, key):
    plant, ctrl, signed = lockstep_flight(daemons, tmp_path / "signed", "--signing-key", key)
    _, _, unsigned = lockstep_flight(daemons, tmp_path / "unsigned")
    for column in signed:
        assert np.array_equal(signed[column], unsigned[column]), column
    ps, cs = plant.summary(), ctrl.summary()
    assert ps["steps"] == cs["steps"] == "2000"
    for s in (ps, cs):
        assert (s["unsigned"], s["bad_signature"], s["replayed"]) == ("0", "0", "0")
    assert (tmp_path / "mavlink.key.timestamp").is_file()  # kept for the next start


def test_a_key_on_one_side_only_flies_nothing_and_both_say_why(daemons, key):
    for keyed in ("plant", "controller"):
        port = free_udp_port()
        plant_key = ("--signing-key", key) if keyed == "plant" else ()
        plant = start_plant(daemons, port, "--duration", "2", *plant_key)
        ctrl_key = ("--signing-key", key) if keyed == "controller" else ()
        ctrl = controller(daemons, port, "--duration", "2", *ctrl_key)
        keyed_side = plant if keyed == "plant" else ctrl
        keyed_side.wait_line(r"refusing unsigned frames .*same --signing-key", timeout=10)
        if keyed == "plant":  # the plant never answers: the controller can only guess
            ctrl.wait_line(r"no state from the plant .* same --signing-key", timeout=10)
        else:  # the controller's frames come signed: the plant sees it
            plant.wait_line(r"signs its frames and this side has no --signing-key", timeout=10)
        time.sleep(0.5)
        for d in (plant, ctrl):
            d.stop(2)
        assert plant.summary()["steps"] == "0"  # nothing flew
        assert int(keyed_side.summary()["unsigned"]) > 0


def frames_of(tlog, kind: str) -> list[bytes]:
    """The raw frames of one message type in a tlog (a capture of the genuine traffic)."""
    log = mavutil.mavlink_connection(str(tlog))
    out = []
    while (m := log.recv_match(type=kind)) is not None:
        out.append(bytes(m.get_msgbuf()))
    return out


def test_forged_replayed_and_unsigned_frames_are_refused_and_change_nothing(daemons, tmp_path, key):
    """Into a signed lockstep flight, on both daemons' ports: unsigned frames, frames of
    another key, frames captured from an earlier flight (replays), and forged frames with a
    far-future timestamp. All are refused and counted; the flight is bit-identical to an
    undisturbed one."""
    _, _, clean = lockstep_flight(daemons, tmp_path / "clean", "--signing-key", key, seconds="20")
    capture = tmp_path / "capture.tlog"
    port = free_udp_port()
    plant = start_plant(
        daemons, port, "--duration", "1", "--signing-key", key, "--out", str(tmp_path / "c")
    )
    ctrl = controller(
        daemons, port, "--duration", "1", "--signing-key", key, "--tlog", str(capture)
    )
    assert ctrl.finish(timeout=30)[0] == 0 and plant.finish(timeout=30)[0] == 0
    replays = frames_of(capture, "HIL_ACTUATOR_CONTROLS")[:20]
    state_replays = frames_of(capture, "HIL_STATE")[:20]
    assert replays[0][2] & 1  # the capture holds signed frames

    mav = wire.new_mavlink(1, 1)
    unsigned = wire.encode_actuator_controls(mav, 10_000, (1100.0,) * 4, 1100.0, True, True)
    other_key = Signer(bytes(32)).sign(unsigned)
    forged = bytearray(Signer(load_key(key)).sign(unsigned))
    forged[-12:-6] = (2**47).to_bytes(6, "little")  # far future; the signature no longer fits
    ltp = LocalTangentPlane()
    fake = VehicleState(0.004, (9.0, 9.0, 9.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    fake_state = wire.encode_hil_state(wire.new_mavlink(1, 25), ltp, fake, (0.0, 0.0, 0.0))
    forged_state = bytearray(Signer(load_key(key)).sign(fake_state))
    forged_state[-12:-6] = (2**47).to_bytes(6, "little")

    out = tmp_path / "attacked"
    plant = start_plant(daemons, port, "--duration", "20", "--out", str(out), "--signing-key", key)
    ctrl = controller(
        daemons, port, "--trajectory", "helix", "--duration", "20", "--signing-key", key
    )
    controller_port = int(plant.wait_line(r"plant: controller at 127\.0\.0\.1:(\d+)").group(1))
    # Let each side hear the other first: a frame captured less than a minute ago would be
    # taken as the first of its stream (MAVLink's rule for new streams); after that, never.
    time.sleep(0.05)
    stop = threading.Event()

    def attack():
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not stop.is_set():
                for frame in (unsigned, other_key, bytes(forged), *replays[:3]):
                    s.sendto(frame, ("127.0.0.1", port))
                for frame in (fake_state, bytes(forged_state), *state_replays[:3]):
                    s.sendto(frame, ("127.0.0.1", controller_port))
                time.sleep(0.01)

    attacker = threading.Thread(target=attack, daemon=True)
    attacker.start()
    try:
        assert plant.finish(timeout=60)[0] == 0
        assert ctrl.finish(timeout=30)[0] == 0, (plant.lines[-3:], ctrl.lines[-5:])
    finally:
        stop.set()
        attacker.join(2.0)
    attacked = load(out / TRUTH_FILE)
    for column in clean:
        assert np.array_equal(clean[column], attacked[column]), column
    ps, cs = plant.summary(), ctrl.summary()
    print(f"\nplant refused {ps['unsigned']} unsigned, {ps['bad_signature']} bad, "
          f"{ps['replayed']} replayed; controller {cs['unsigned']}, {cs['bad_signature']}, "
          f"{cs['replayed']}")  # fmt: skip
    for s in (ps, cs):
        assert int(s["unsigned"]) > 10 and int(s["bad_signature"]) > 20
        assert int(s["replayed"]) > 20
    assert cs["failsafes"] == "0"
    assert int(ps["unmatched"]) <= int(ps["resent"])  # only answers to states sent again


def test_a_plant_reachable_from_other_hosts_needs_a_key(tmp_path, key):
    port = free_udp_port()
    refused = subprocess.run(
        [*CLI, "plant", "--listen", f"udpin:0.0.0.0:{port}", "--duration", "0.1"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert refused.returncode == 2
    assert "takes motor commands from any host" in refused.stderr
    loose = tmp_path / "loose.key"
    loose.write_text(PASSPHRASE)
    os.chmod(loose, 0o644)
    bad = subprocess.run(
        [*CLI, "plant", "--signing-key", str(loose)], capture_output=True, text=True, timeout=30
    )
    assert bad.returncode == 2
    assert "readable by others" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_mavproxy_with_the_passphrase_reads_the_signed_telemetry(daemons, tmp_path, key):
    """MAVProxy, headless, as the ground station: with the passphrase (and unsigned frames
    refused: `set allow_unsigned 0`) it takes the signed telemetry and forwards it; a second
    MAVProxy with another passphrase, fed the same frames, takes nothing."""
    pytest.importorskip("MAVProxy", reason="pip install --no-deps mavproxy (the README says)")
    gcs_port, relay_port = free_udp_port(), free_udp_port()
    good, bad = Listener(), Listener()
    proxies = []
    try:
        for master, out, passphrase in (
            (gcs_port, [good.port, relay_port], PASSPHRASE),
            (relay_port, [bad.port], "another-passphrase"),
        ):
            outs = [arg for p in out for arg in ("--out", f"udpout:127.0.0.1:{p}")]
            proxies.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "MAVProxy.mavproxy",
                        "--master",
                        f"udpin:127.0.0.1:{master}",
                        *outs,
                        "--daemon",
                        "--non-interactive",
                        "--default-modules=",
                        "--cmd",
                        f"set allow_unsigned 0; module load signing; signing key {passphrase}",
                    ],
                    cwd=tmp_path,
                    env={**os.environ, "HOME": str(tmp_path)},
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        time.sleep(2.0)  # MAVProxy up and listening
        port = free_udp_port()
        plant = start_plant(daemons, port, "--realtime", "--duration", "4", "--signing-key", key)
        ctrl = controller(
            daemons,
            port,
            "--realtime",
            "--duration",
            "4",
            "--signing-key",
            key,
            gcs=f"udpout:127.0.0.1:{gcs_port}",
        )
        assert ctrl.finish(timeout=30)[0] == 0 and plant.finish(timeout=30)[0] == 0
        time.sleep(0.5)
    finally:
        for p in proxies:
            p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
        taken, refused = good.close(), bad.close()
    types = {m.get_type() for m in taken}
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS"} <= types
    vehicle = [m for m in taken if m.get_srcSystem() == 1]
    assert vehicle and all(m.get_msgbuf()[2] & 1 for m in vehicle)  # forwarded still signed
    assert len([m for m in taken if m.get_type() == "ATTITUDE"]) > 50
    assert refused == []


# --- zenoh: TLS, passwords, ACL -------------------------------------------------------------


@pytest.fixture
def secure_dir(tmp_path):
    port = free_tcp_port()
    d = tmp_path / "secure"
    res = subprocess.run(
        [*CLI, "secure", "init", str(d), "--listen", f"tls/127.0.0.1:{port}", "--connect",
         f"tls/localhost:{port}"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "quadctl up --realtime --secure" in res.stdout
    return d


def test_secure_init_writes_private_files_and_refuses_to_overwrite(secure_dir):
    assert oct(secure_dir.stat().st_mode & 0o777) == "0o700"
    names = {p.name for p in secure_dir.iterdir()}
    assert {"mavlink.key", "ca.pem", "users.txt", "router.json5", "sender.json5"} <= names
    assert all(p.stat().st_mode & 0o077 == 0 for p in secure_dir.iterdir())
    for role in ("router", "controller", "sender", "watcher"):
        make_config(str(secure_dir / f"{role}.json5"))  # loads, its files found beside it
    again = subprocess.run(
        [*CLI, "secure", "init", str(secure_dir)], capture_output=True, text=True
    )
    assert again.returncode == 2 and "--force" in again.stderr


def open_as(secure_dir, role):
    return zenoh.open(make_config(str(secure_dir / f"{role}.json5")))


def test_only_the_sender_moves_the_vehicle_through_the_secured_router(daemons, secure_dir):
    router = daemons("router", "--zenoh-config", str(secure_dir / "router.json5"))
    router.wait_line("router: .* listening on tls/")
    port = free_udp_port()
    key = str(secure_dir / "mavlink.key")
    plant = start_plant(daemons, port, "--realtime", "--signing-key", key)
    ctrl = daemons(
        "controller", "--plant", f"udpout:127.0.0.1:{port}", "--gcs", "none", "--realtime",
        "--signing-key", key, "--zenoh-config", str(secure_dir / "controller.json5"),
    )  # fmt: skip
    ctrl.wait_line("zenoh on")
    endpoint = json.loads(
        make_config(str(secure_dir / "sender.json5")).get_json("connect/endpoints")
    )[0]

    # No certificate (and no TLS, or TLS without a client certificate): no session at all.
    for config in (
        make_config(None, connect=endpoint.replace("tls/", "tcp/")),
        zenoh.Config.from_json5(json.dumps({
            "mode": "client", "connect": {"endpoints": [endpoint]},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": {"root_ca_certificate": str(secure_dir / "ca.pem")}}},
        })),
    ):  # fmt: skip
        config.insert_json5("connect/timeout_ms", "1000")
        config.insert_json5("connect/exit_on_failure", "true")
        with pytest.raises(zenoh.ZError):
            zenoh.open(config).close()

    watcher = open_as(secure_dir, "watcher")
    sender = None
    try:
        states = []
        sub = watcher.declare_subscriber("quadctl/uav1/state", lambda s: states.append(1))
        deadline = time.monotonic() + 10
        while not states and time.monotonic() < deadline:
            time.sleep(0.05)
        assert states, "the watcher gets the state"
        # The watcher may read, not command: its put changes nothing, its query times out.
        watcher.put("quadctl/uav1/setpoint", b'{"position":[3,3,3]}')
        replies = list(watcher.get("quadctl/uav1/setpoint", payload=b'{"position":[3,3,3]}',
                                   timeout=2.0))  # fmt: skip
        assert not [r for r in replies if r.ok is not None]
        # It may read the published schemas.
        replies = [r.ok for r in watcher.get("quadctl/uav1/schema", timeout=5.0) if r.ok]
        assert len(replies) == 1
        assert json.loads(replies[0].payload.to_bytes()) == schemas.json_schemas()
        time.sleep(0.5)
        sub.undeclare()
        # The sender's command is taken and flown.
        sent = subprocess.run(
            [*CLI, "send", "setpoint", "1", "0", "2", "--zenoh-config",
             str(secure_dir / "sender.json5")],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        assert sent.returncode == 0, sent.stderr
        watched = subprocess.run(
            [*CLI, "watch", "--count", "1", "--zenoh-config", str(secure_dir / "watcher.json5")],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        assert watched.returncode == 0 and watched.stdout.startswith("t "), watched.stderr
        sender = Client(session=open_as(secure_dir, "sender"))
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            state = sender.latest_state()
            if np.allclose(state["position"], [1.0, 0.0, 2.0], atol=0.05):
                break
            time.sleep(0.2)
        assert np.allclose(state["position"], [1.0, 0.0, 2.0], atol=0.05), state
    finally:
        watcher.close()
        if sender is not None:
            sender.close()
    ctrl.stop(2)
    summary = ctrl.summary()
    assert summary["commands_accepted"] == "1" and summary["commands_rejected"] == "0"
    plant.stop(2)
    assert plant.summary()["unsigned"] == "0"


def test_up_secure_flies_with_all_of_it(secure_dir, tmp_path):
    res = subprocess.run(
        [*CLI, "up", "--realtime", "--secure", str(secure_dir), "--duration", "3", "--gcs",
         "none", "--out", str(tmp_path / "run"), "--json"],
        capture_output=True, text=True, timeout=90,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["settle_time_s"] == pytest.approx(0.834, abs=0.03)
    assert "secured: signed MAVLink, zenoh over TLS" in res.stderr
    plant = [line for line in res.stderr.splitlines() if line.startswith("plant: summary")]
    refusals = [line for line in res.stderr.splitlines() if "refusing" in line]
    if len(plant) != 1:  # seen missing in fresh clones: the whole stderr, untruncated
        print(res.stderr)
    assert len(plant) == 1 and " unsigned=0 " in plant[0], (plant, refusals)
    tlog = mavutil.mavlink_connection(str(tmp_path / "run" / "flight.tlog"))
    first = tlog.recv_match(type="HIL_ACTUATOR_CONTROLS")
    assert first is not None and first.get_msgbuf()[2] & 1  # signed on the wire
