"""The zenoh side of the controller and of `quadctl send`/`watch` (SPEC §5).

Default session: peer mode, multicast scouting off; the controller listens on
tcp/127.0.0.1:7447 and clients connect there. A JSON5 file (`--zenoh-config`) replaces the
default whole, so router mode, TLS, user/password or ACL are configuration, not code.
Every session is closed on every exit path: zenoh-python hangs the interpreter at exit
otherwise.
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections.abc import Callable
from pathlib import Path

import zenoh

from bridge import schemas
from bridge.schemas import FlightVolume, Keys, SchemaError
from quadctl.commands import Event

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"

zenoh.init_log_from_env_or("error")


class ZenohConfigError(ValueError):
    """A zenoh configuration that cannot be used, or a session that cannot open."""


def make_config(
    config_file: str | None, *, listen: str | None = None, connect: str | None = None
) -> zenoh.Config:
    """`config_file` as is, or the default peer session listening on / connecting to an
    endpoint (multicast scouting off)."""
    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise ZenohConfigError(f"--zenoh-config: {config_file}: no such file")
        try:
            config = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises ZError with the parser's message
            raise ZenohConfigError(f"--zenoh-config: {config_file}: {exc}") from None
        _resolve_files(config, path)
        return config
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    for what, endpoint in (("listen", listen), ("connect", connect)):
        if endpoint is None:
            continue
        try:
            config.insert_json5(f"{what}/endpoints", json.dumps([endpoint]))
        except zenoh.ZError:
            raise ZenohConfigError(
                f"--zenoh-endpoint: {endpoint!r}: expected PROTOCOL/ADDRESS, e.g. "
                f"{DEFAULT_ENDPOINT}"
            ) from None
    return config


#: The settings that name files (TLS certificates and keys, the password dictionary).
FILE_SETTINGS = (
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
    "transport/auth/usrpwd/dictionary_file",
)


def _resolve_files(config: zenoh.Config, path: Path) -> None:
    """Relative file names in a configuration are relative to its file (zenoh would take
    them relative to the working directory); each must exist."""
    for key in FILE_SETTINGS:
        value = json.loads(config.get_json(key))
        if value is None:
            continue
        target = Path(value)
        if not target.is_absolute():
            target = path.parent / target
        if not target.is_file():
            raise ZenohConfigError(f"--zenoh-config: {path}: {key}: no such file {target}")
        config.insert_json5(key, json.dumps(str(target.resolve())))


def open_session(config: zenoh.Config) -> zenoh.Session:
    try:
        return zenoh.open(config)
    except Exception as exc:
        raise ZenohConfigError(f"cannot open the zenoh session: {exc}") from None


OnCommand = Callable[[str, object, Callable[[bool, str | None], None]], None]


class FleetWatch:
    """The fleet's states and plans (quadctl/*/state, /plan), each decoded once: a state
    stored once in the position table every monitor of this process reads (a
    `SeparationMonitor` per vehicle; each skips its own), a plan given to each. The
    states of this process's own vehicles are not heard back through zenoh: each vehicle
    puts its position in the table as it publishes it (`SeparationMonitor.own_position`)."""

    def __init__(self, session: zenoh.Session, monitors: list):
        self.monitors = monitors
        self.positions = monitors[0].positions  # the first's table, shared by all
        for monitor in monitors[1:]:
            monitor.positions = self.positions
        self.bad_payloads = 0
        self._entities = [
            session.declare_subscriber(
                schemas.FLEET_STATES, self._on_state, allowed_origin=zenoh.Locality.REMOTE
            ),
            session.declare_subscriber(schemas.FLEET_PLANS, self._on_plan),
        ]

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            position = schemas.decode_state(sample.payload.to_bytes())["position"]
        except SchemaError:
            self.bad_payloads += 1
            return
        if None not in position:
            self.positions.observe(schemas.vehicle_of(str(sample.key_expr)), position)

    def _on_plan(self, sample: zenoh.Sample) -> None:
        try:
            plan = schemas.decode_plan(sample.payload.to_bytes())
        except SchemaError:
            self.bad_payloads += 1
            return
        name = schemas.vehicle_of(str(sample.key_expr))
        for monitor in self.monitors:
            monitor.plan(name, plan)

    def close(self) -> None:
        for entity in self._entities:
            with contextlib.suppress(Exception):  # already gone with the session
                entity.undeclare()
        self._entities.clear()


class ControllerLink:
    """Controller endpoints: command subscribers and queryables, state and status
    publishers, and the liveliness token `quadctl/<v>/alive`.

    Payloads are validated on zenoh's threads; a valid command goes to `on_command(kind,
    command, done)`, whose `done(ok, error)` answers the query (if any) and publishes the
    status event. A refusal never reaches the controller, so it never changes the flight.
    """

    def __init__(
        self, session: zenoh.Session, keys: Keys, volume: FlightVolume, on_command: OnCommand
    ):
        self.session, self.keys, self.volume = session, keys, volume
        self._on_command = on_command
        self._lock = threading.Lock()
        self.accepted = 0
        self.rejected = 0
        self._state = session.declare_publisher(
            keys.state, congestion_control=zenoh.CongestionControl.DROP
        )
        # DROP for the status too: a congested subscriber must never stall the controller
        self._status = session.declare_publisher(
            keys.status, congestion_control=zenoh.CongestionControl.DROP
        )
        self._entities = []
        for kind in schemas.COMMAND_KINDS:  # after the publishers: a command may come at once
            key = keys.command(kind)
            self._entities.append(
                session.declare_subscriber(
                    key, lambda sample, kind=kind: self._on_put(kind, sample)
                )
            )
            self._entities.append(
                session.declare_queryable(key, lambda query, kind=kind: self._on_query(kind, query))
            )
        self._schemas = schemas.encode_schemas(volume)  # with this controller's volume
        self._entities.append(session.declare_queryable(keys.schema, self._on_schema_query))
        self._token = session.liveliness().declare_token(keys.alive)
        self._plan = session.declare_publisher(keys.plan)

    def publish_plan(self, samples) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._plan.put(schemas.encode_plan(samples))

    def publish_state(self, payload: bytes) -> None:
        self._state.put(payload)

    def publish_status(self, event: str, **fields) -> None:
        with contextlib.suppress(zenoh.ZError):  # undeclared while stopping
            self._status.put(schemas.encode_status(event, **fields))

    def _count(self, ok: bool) -> None:
        with self._lock:
            if ok:
                self.accepted += 1
            else:
                self.rejected += 1

    def _decode(self, kind: str, payload) -> object:
        raw = payload.to_bytes() if payload is not None else b""
        return schemas.decode(kind, raw, self.volume)

    def _refuse(self, kind: str, error: str) -> None:
        self._count(False)
        self.publish_status(Event.REJECTED, kind=kind, error=error)

    def _on_put(self, kind: str, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            cmd = self._decode(kind, sample.payload)
        except SchemaError as exc:
            self._refuse(kind, str(exc))
            return
        self._on_command(kind, cmd, lambda ok, error: self._settled(kind, ok, error))

    def _on_query(self, kind: str, query: zenoh.Query) -> None:
        key = query.key_expr
        try:
            cmd = self._decode(kind, query.payload)
        except SchemaError as exc:
            self._refuse(kind, str(exc))
            query.reply(key, schemas.ack_error(str(exc)))
            query.drop()
            return

        def done(ok: bool, error: str | None) -> None:
            self._settled(kind, ok, error)
            with contextlib.suppress(zenoh.ZError):  # the asker or the session has gone
                query.reply(key, schemas.ack_ok() if ok else schemas.ack_error(error or "refused"))
                query.drop()

        self._on_command(kind, cmd, done)

    def _on_schema_query(self, query: zenoh.Query) -> None:
        """quadctl/<v>/schema: the JSON Schema of every payload, {name: schema}."""
        with contextlib.suppress(zenoh.ZError):  # the asker or the session has gone
            query.reply(query.key_expr, self._schemas)
            query.drop()

    def _settled(self, kind: str, ok: bool, error: str | None) -> None:
        if ok:
            self._count(True)
        else:
            self._refuse(kind, error or "refused")

    def close(self) -> None:
        for entity in (self._token, self._state, self._status, self._plan, *self._entities):
            with contextlib.suppress(Exception):  # already gone with the session
                entity.undeclare()
        self._entities.clear()
