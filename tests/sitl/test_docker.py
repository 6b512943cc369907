"""docker/: every compose command is a real `quadctl` subcommand with valid options."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from quadctl.cli.main import build_parser

DOCKER = Path(__file__).resolve().parents[2] / "docker"


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def test_compose_has_the_three_services(compose):
    assert set(compose["services"]) == {"plant", "controller", "zenoh-router"}


@pytest.mark.parametrize("service", ["plant", "controller", "zenoh-router"])
def test_every_command_parses(compose, service):
    spec = compose["services"][service]
    assert spec["image"] == "quadctl:latest"
    assert spec["build"]["dockerfile"] == "docker/Dockerfile"
    command = spec["command"]
    assert all(isinstance(word, str) for word in command), command
    try:
        args = build_parser().parse_args(command)
    except SystemExit as exc:  # argparse's way of refusing
        pytest.fail(f"{service}: quadctl {' '.join(command)} is refused ({exc})")
    assert args.command == command[0]


def test_the_daemons_find_each_other_across_containers(compose):
    services = compose["services"]
    plant = build_parser().parse_args(services["plant"]["command"])
    controller = build_parser().parse_args(services["controller"]["command"])
    assert plant.listen == "udpin:0.0.0.0:4560"  # reachable from the other container
    assert controller.plant == "udpout:plant:4560"  # the plant service by name
    assert plant.realtime == controller.realtime


def test_nothing_listens_beyond_loopback_unsigned(compose):
    """A daemon reachable from other hosts signs and verifies: the plant's 0.0.0.0 and both
    ends of its link carry the same key."""
    services = compose["services"]
    plant = build_parser().parse_args(services["plant"]["command"])
    controller = build_parser().parse_args(services["controller"]["command"])
    assert plant.signing_key and plant.signing_key == controller.signing_key
    assert not plant.allow_unsigned


@pytest.fixture(scope="module")
def secrets(compose, tmp_path_factory):
    """`quadctl secure init` run with the compose file's x-secure-init arguments, as the
    compose file's comment tells the user to."""
    directory = tmp_path_factory.mktemp("compose") / "secrets"
    args = build_parser().parse_args(["secure", "init", str(directory), *compose["x-secure-init"]])
    assert args.func(args) == 0
    return directory


def mounted(spec: dict, path: str, secrets: Path) -> Path:
    """The host file behind a container path of a service (its ../secrets mount)."""
    for volume in spec["volumes"]:
        host, container = volume.split(":")[:2]
        if path.startswith(container + "/") and host == "../secrets":
            return secrets / path[len(container) + 1 :]
    raise AssertionError(f"{path} is in no mount of {spec['volumes']}")


def test_the_services_find_their_secrets_and_the_router(compose, secrets):
    from bridge.signing import load_key
    from bridge.zenoh_link import make_config

    services = compose["services"]
    plant = build_parser().parse_args(services["plant"]["command"])
    load_key(mounted(services["plant"], plant.signing_key, secrets))
    controller = build_parser().parse_args(services["controller"]["command"])
    config = make_config(str(mounted(services["controller"], controller.zenoh_config, secrets)))
    assert json.loads(config.get_json("connect/endpoints"))[0] == "tls/zenoh-router:7447"
    router = build_parser().parse_args(services["zenoh-router"]["command"])
    config = make_config(str(mounted(services["zenoh-router"], router.zenoh_config, secrets)))
    assert json.loads(config.get_json("listen/endpoints")) == ["tls/0.0.0.0:7447"]
    assert json.loads(config.get_json("access_control/enabled"))


def test_dockerfile_installs_the_package():
    text = (DOCKER / "Dockerfile").read_text()
    assert "FROM python:3.11-slim" in text
    assert "pip install --no-cache-dir ." in text
    for package in ("quadctl", "plant", "bridge"):
        assert f"COPY {package} ./{package}" in text
    assert 'ENTRYPOINT ["quadctl"]' in text


def test_router_relays_between_clients_and_stops_on_sigint():
    """The compose file's zenoh-router service: `quadctl router` in a process of its own."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    router = subprocess.Popen(
        [sys.executable, "-m", "quadctl", "router", "--listen", endpoint],
        stderr=subprocess.PIPE,
        text=True,
    )
    sessions = []
    try:
        assert "listening on" in router.stderr.readline()

        def client() -> zenoh.Session:
            config = zenoh.Config()
            config.insert_json5("mode", '"client"')
            config.insert_json5("connect/endpoints", json.dumps([endpoint]))
            config.insert_json5("scouting/multicast/enabled", "false")
            sessions.append(zenoh.open(config))
            return sessions[-1]

        got = threading.Event()
        received = []
        listener, sender = client(), client()
        listener.declare_subscriber(
            "quadctl/test", lambda sample: (received.append(sample.payload.to_bytes()), got.set())
        )
        deadline = time.monotonic() + 5.0
        while not got.is_set() and time.monotonic() < deadline:
            sender.put("quadctl/test", b"through the router")
            got.wait(0.1)
        assert received and received[0] == b"through the router"
        start = time.monotonic()
        router.send_signal(signal.SIGINT)
        router.wait(timeout=10)
        assert time.monotonic() - start < 1.5
        assert router.returncode == 0
    finally:
        for session in sessions:
            session.close()
        if router.poll() is None:
            router.kill()
            router.wait()
