"""`quadctl send`, `watch` and `schema`: a zenoh client of a running controller (SPEC §5).

`send` puts the command as a zenoh query and waits for the controller's acknowledgement:
exit 0 when it was taken, 1 with the controller's error when refused, 2 when no
controller answered within the timeout.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

from bridge import schemas
from bridge.zenoh_link import DEFAULT_ENDPOINT, make_config, open_session
from quadctl import reports
from quadctl.cli.options import flight_volume, positive_float, positive_int

EXIT_TAKEN, EXIT_REFUSED, EXIT_NO_ANSWER = 0, 1, 2
SCHEMA_NAMES = (*schemas.SCHEMA_NAMES, *reports.REPORTS)  # the zenoh payloads, the reports


def add_zenoh_options(p: argparse.ArgumentParser, role: str) -> None:
    p.add_argument(
        "--vehicle",
        default=schemas.DEFAULT_VEHICLE,
        metavar="NAME",
        help="vehicle name in the key expressions quadctl/NAME/... (default uav1)",
    )
    p.add_argument(
        "--zenoh-config",
        metavar="FILE.json5",
        help="zenoh configuration replacing the default peer session (router, TLS, ACL)",
    )
    what = "listen on" if role == "controller" else "connect to"
    p.add_argument(
        "--zenoh-endpoint",
        default=DEFAULT_ENDPOINT,
        metavar="ENDPOINT",
        help=f"endpoint to {what} when no --zenoh-config is given (default {DEFAULT_ENDPOINT})",
    )


def _client_session(args):
    if args.zenoh_config:
        return open_session(make_config(args.zenoh_config))
    return open_session(make_config(None, connect=args.zenoh_endpoint))


def _payload(args) -> tuple[str, bytes]:
    """The key kind and the JSON payload of a `send` command line."""
    if args.kind == "setpoint":
        return "setpoint", schemas.encode_setpoint(tuple(args.position), yaw=args.yaw)
    if args.kind == "waypoints":
        if args.file and args.point:
            raise ValueError("give either FILE.json or --point, not both")
        if args.file:
            path = Path(args.file)
            if not path.is_file():
                raise ValueError(f"{args.file}: no such file")
            return "waypoints", path.read_bytes()
        if not args.point:
            raise ValueError("waypoints need FILE.json or at least one --point X Y Z")
        points = [(tuple(p), args.yaw) for p in args.point]
        return "waypoints", schemas.encode_waypoints(points, args.speed)
    position = tuple(args.position) if args.position else None
    if args.name == "helix" and position is not None:
        raise ValueError("helix takes no --position")
    return "trajectory", schemas.encode_trajectory(args.name, position=position, yaw=args.yaw)


def cmd_send(args) -> int:
    try:
        kind, payload = _payload(args)
    except ValueError as exc:
        print(f"quadctl send: error: {exc}", file=sys.stderr)
        return EXIT_NO_ANSWER
    key = schemas.keys(args.vehicle).command(kind)
    session = _client_session(args)
    try:
        deadline = time.monotonic() + args.timeout
        while True:  # the first get can race the session's connection; retry until the timeout
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            for reply in session.get(key, payload=payload, timeout=remaining):
                if reply.ok is None:
                    continue
                ok, error = schemas.decode_ack(reply.ok.payload.to_bytes())
                if ok:
                    print(f"{kind}: taken by {args.vehicle}")
                    return EXIT_TAKEN
                print(f"{kind}: refused by {args.vehicle}: {error}", file=sys.stderr)
                return EXIT_REFUSED
            time.sleep(0.1)
    finally:
        session.close()
    print(
        f"quadctl send: no controller answered on {key} within {args.timeout:g} s", file=sys.stderr
    )
    return EXIT_NO_ANSWER


def _fmt(vec) -> str:
    return "[" + ", ".join("   nan" if v is None else f"{v:7.3f}" for v in vec) + "]"


FLEET_REFRESH_S = 0.5  # the fleet table is redrawn this often (and plain lines printed)


def fleet_table(seen: dict[str, dict]) -> list[str]:
    """A row per vehicle seen: mode, position, error, link health, nearest neighbour."""
    rows = [f"{'vehicle':<10} {'t':>8}  {'mode':<10} {'position':<27} {'|error| m':>9}  "
            f"{'loss':>5} {'age p99':>8}  nearest"]  # fmt: skip
    for name in sorted(seen):
        s = seen[name]
        err = s["error"]
        size = None if None in err else sum(e * e for e in err) ** 0.5
        link = s.get("link") or {}
        near = s.get("nearest")
        loss, age = link.get("loss"), link.get("age_p99_ms")
        rows.append(
            f"{name:<10} {s['t'] if s['t'] is not None else float('nan'):8.2f}  "
            f"{s['mode']:<10} {_fmt(s['position']):<27} "
            f"{'n/a' if size is None else f'{size:.3f}':>9}  "
            f"{'' if loss is None else f'{loss:.0%}':>5} "
            f"{'' if age is None else f'{age:.1f} ms':>8}  "
            + (f"{near['vehicle']} {near['distance_m']:.2f} m" if near else "-")
        )
    return rows


def watch_fleet(args, session) -> int:
    """Every vehicle's state (quadctl/*/state) as a table: redrawn in place on a terminal,
    printed as lines otherwise; separation and other status events as they come."""
    import threading

    seen: dict[str, dict] = {}
    events: list[str] = []
    lock = threading.Lock()

    def on_state(sample):
        name = schemas.vehicle_of(str(sample.key_expr))
        try:
            state = schemas.decode_state(sample.payload.to_bytes())
        except schemas.SchemaError:
            return
        with lock:
            seen[name] = state

    def on_status(sample):
        text = sample.payload.to_bytes().decode("utf-8", "replace")
        with lock:
            events.append(f"{schemas.vehicle_of(str(sample.key_expr))}: {text}")

    subscribers = [
        session.declare_subscriber(schemas.FLEET_STATES, on_state),
        session.declare_subscriber("quadctl/*/status", on_status),
    ]
    terminal = sys.stdout.isatty()
    drawn = 0
    deadline = None if args.timeout is None else time.monotonic() + args.timeout
    try:
        while args.count is None or drawn < args.count:
            if deadline is not None and time.monotonic() >= deadline:
                break
            time.sleep(FLEET_REFRESH_S)
            with lock:
                rows, news = fleet_table(seen), events[:]
                events.clear()
            if len(rows) == 1:
                continue
            if terminal:
                print("\x1b[H\x1b[2J" + "\n".join(rows), flush=True)  # home, clear, table
            else:
                print("\n".join(rows), flush=True)
            for line in news[-10:]:
                print(f"status {line}", flush=True)
            drawn += 1
    except KeyboardInterrupt:
        pass
    finally:
        _close(subscribers, session)
    return _watched(drawn, schemas.FLEET_STATES)


def cmd_watch(args) -> int:
    import queue

    if args.fleet:
        return watch_fleet(args, _client_session(args))
    keys = schemas.keys(args.vehicle)
    session = _client_session(args)
    inbox: queue.Queue = queue.Queue(maxsize=1000)

    def put(kind):
        def callback(sample):
            with contextlib.suppress(queue.Full):  # a slow terminal drops, never blocks zenoh
                inbox.put_nowait((kind, sample.payload.to_bytes()))

        return callback

    subscribers = [
        session.declare_subscriber(keys.state, put("state")),
        session.declare_subscriber(keys.status, put("status")),
    ]
    shown = 0
    deadline = None if args.timeout is None else time.monotonic() + args.timeout
    try:
        while args.count is None or shown < args.count:
            wait = 0.5 if deadline is None else deadline - time.monotonic()
            if deadline is not None and wait <= 0:
                break
            try:
                kind, raw = inbox.get(timeout=min(0.5, wait))
            except queue.Empty:
                continue
            if kind == "status":
                print(f"status: {raw.decode('utf-8', 'replace')}", flush=True)
                continue
            if args.json:
                print(raw.decode("utf-8", "replace"), flush=True)
            else:
                try:
                    s = schemas.decode_state(raw)
                except schemas.SchemaError as exc:
                    print(f"quadctl watch: ignoring a malformed state: {exc}", file=sys.stderr)
                    continue
                print(
                    f"t {s['t']:8.2f}  p {_fmt(s['position'])}  e {_fmt(s['error'])}  "
                    f"rpy {_fmt(s['attitude'])}  {s['mode']}",
                    flush=True,
                )
            shown += 1
    except KeyboardInterrupt:
        pass
    finally:
        _close(subscribers, session)
    return _watched(shown, keys.state)


def _close(subscribers, session) -> None:
    for sub in subscribers:
        sub.undeclare()
    session.close()


def _watched(shown: int, key: str) -> int:
    """The exit status of a watch that showed `shown` states (2: none came)."""
    if shown == 0:
        print(f"quadctl watch: no state on {key}", file=sys.stderr)
        return EXIT_NO_ANSWER
    return 0


def _ask_schemas(args) -> dict | None:
    """The schemas a running controller publishes on quadctl/<v>/schema, or None."""
    key = schemas.keys(args.vehicle).schema
    session = _client_session(args)
    try:
        deadline = time.monotonic() + args.timeout
        while (remaining := deadline - time.monotonic()) > 0:  # the first get may race
            for reply in session.get(key, timeout=remaining):
                if reply.ok is not None:
                    return json.loads(reply.ok.payload.to_bytes())
            time.sleep(0.1)
    finally:
        session.close()
    return None


def _schema_refusal(args) -> str | None:
    """Why `quadctl schema` cannot do what `args` ask (None: it can)."""
    unknown = sorted(set(args.names) - set(SCHEMA_NAMES))
    if unknown:
        return f"no schema {unknown[0]!r}; allowed: {', '.join(SCHEMA_NAMES)}"
    if args.live and args.flight_volume is not None:
        return (
            "--live prints the controller's own flight volume; --flight-volume is for the "
            "schemas of this quadctl"
        )
    local = [name for name in args.names if name in reports.REPORTS]
    if args.live and local:
        return f"{local[0]} is this quadctl's, not a controller's: drop --live"
    return None


def cmd_schema(args) -> int:
    refusal = _schema_refusal(args)
    if refusal is not None:
        print(f"quadctl schema: error: {refusal}", file=sys.stderr)
        return EXIT_NO_ANSWER
    if args.live:
        found = _ask_schemas(args)
        if found is None:
            key = schemas.keys(args.vehicle).schema
            print(
                f"quadctl schema: no controller answered on {key} within {args.timeout:g} s",
                file=sys.stderr,
            )
            return EXIT_NO_ANSWER
    else:
        found = schemas.json_schemas(args.flight_volume or schemas.DEFAULT_VOLUME)
        found.update(reports.json_schemas())
    chosen = {name: found[name] for name in args.names or found}
    if args.out is None:
        one = chosen[args.names[0]] if len(args.names) == 1 else chosen
        print(json.dumps(one, indent=2, ensure_ascii=False))
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, schema in chosen.items():
        path = out / f"{name}.json"
        path.write_text(json.dumps(schema, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
        print(path)
    return 0


def add_client_parsers(sub) -> None:
    """Register `send`, `watch` and `schema` on the main parser's subparsers."""
    p = sub.add_parser(
        "send",
        help="send a setpoint, waypoints or a trajectory over zenoh",
        description="Send a command to a running controller and wait for its "
        "acknowledgement: exit 0 taken, 1 refused, 2 no answer.",
    )
    kinds = p.add_subparsers(dest="kind", metavar="KIND", parser_class=type(p))
    kinds.required = True
    common = argparse.ArgumentParser(add_help=False)
    add_zenoh_options(common, "client")
    common.add_argument(
        "--timeout",
        type=positive_float,
        default=5.0,
        metavar="S",
        help="seconds to wait for the acknowledgement (default 5)",
    )

    def add_kind(name: str, text: str) -> argparse.ArgumentParser:
        return kinds.add_parser(name, help=text, description=text, parents=[common])

    sp = add_kind("setpoint", "fly to X Y Z (ENU, m) and hold")
    sp.add_argument("position", type=float, nargs=3, metavar=("X", "Y", "Z"))
    sp.add_argument("--yaw", type=float, default=0.0, help="rad, ENU (default 0)")
    wp = add_kind("waypoints", "fly through waypoints on a smooth (C2) trajectory")
    wp.add_argument(
        "file",
        nargs="?",
        metavar="FILE.json",
        help='a waypoints payload: {"waypoints":[{"position":[x,y,z]},...]}',
    )
    wp.add_argument(
        "--point",
        type=float,
        nargs=3,
        action="append",
        metavar=("X", "Y", "Z"),
        help="a waypoint (repeat for more)",
    )
    wp.add_argument("--speed", type=float, default=1.0, help="cruise speed, m/s (default 1)")
    wp.add_argument("--yaw", type=float, default=0.0, help="yaw at every --point (default 0)")
    tp = add_kind("trajectory", "a named trajectory: helix | hover")
    tp.add_argument("name", choices=schemas.TRAJECTORY_TYPES)
    tp.add_argument(
        "--position",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="hover point (default: where the reference is)",
    )
    tp.add_argument("--yaw", type=float, default=0.0)
    p.set_defaults(func=cmd_send)

    p = sub.add_parser(
        "watch",
        help="print a controller's live state",
        description="Print quadctl/<vehicle>/state and status as they arrive.",
    )
    add_zenoh_options(p, "client")
    p.add_argument("--count", type=positive_int, metavar="N", help="stop after N states")
    p.add_argument("--timeout", type=positive_float, metavar="S", help="stop after S seconds")
    p.add_argument("--json", action="store_true", help="print the raw JSON states")
    p.add_argument(
        "--fleet",
        action="store_true",
        help="every vehicle seen: a table (mode, position, error, link, nearest neighbour) "
        "redrawn in place on a terminal, plain lines otherwise; --count N tables",
    )
    p.set_defaults(func=cmd_watch)

    names = ", ".join(SCHEMA_NAMES)
    p = sub.add_parser(
        "schema",
        help="print or write the JSON Schema of every zenoh payload and of up --json",
        description="The JSON Schema (draft 2020-12) of the payloads on quadctl/<vehicle>/... "
        f"({', '.join(schemas.SCHEMA_NAMES)}; `ack` is the reply to a command sent as a "
        "query), from this quadctl or, with --live, as a running controller publishes them "
        "on quadctl/<vehicle>/schema (its own flight volume in the position bounds); and of "
        f"the reports of `quadctl up --json` ({', '.join(reports.REPORTS)}: one vehicle, a "
        "fleet). `quadctl schema --out docs/schemas` writes the repository's copies.",
    )
    p.add_argument("names", nargs="*", metavar="NAME", help=f"only these: {names}")
    p.add_argument("--out", metavar="DIR", help="write DIR/NAME.json instead of printing")
    p.add_argument(
        "--flight-volume",
        type=flight_volume,
        metavar="XMAX,YMAX,ZMIN,ZMAX",
        help="the position bounds to publish (default 100,100,0,100, the controller's default)",
    )
    p.add_argument("--live", action="store_true", help="ask a running controller over zenoh")
    add_zenoh_options(p, "client")
    p.add_argument(
        "--timeout", type=positive_float, default=5.0, help="--live: seconds to wait (default 5)"
    )
    p.set_defaults(func=cmd_schema)
