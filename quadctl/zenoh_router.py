"""`quadctl router`: a zenoh session in router mode, the meeting point of SPEC §5 when the
controller and its senders run in different containers or hosts (docker/compose.yaml)."""

from __future__ import annotations

import json
import signal
import sys
import threading

DEFAULT_LISTEN = ("tcp/0.0.0.0:7447",)


def router_config(listen: list[str] | tuple[str, ...]):
    """Router mode on `listen`, multicast scouting off (peers name the router explicitly)."""
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("router"))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def run_router(listen: list[str] | None, config_file: str | None = None) -> int:
    """Serve until SIGINT/SIGTERM; exit status 2 when the session cannot open. With
    `config_file` (router mode, TLS, ACL: `quadctl secure init`) it replaces the default,
    and `listen` adds endpoints to it."""
    import zenoh

    from bridge.zenoh_link import ZenohConfigError, make_config

    if config_file is not None:
        try:
            config = make_config(config_file)
        except ZenohConfigError as exc:
            print(f"quadctl: error: {exc}", file=sys.stderr)
            return 2
        if listen:
            config.insert_json5("listen/endpoints", json.dumps(list(listen)))
        endpoints = tuple(json.loads(config.get_json("listen/endpoints")) or ())
    else:
        endpoints = tuple(listen) if listen else DEFAULT_LISTEN
        config = router_config(endpoints)
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        print(f"quadctl: error: router on {', '.join(endpoints)}: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"router: {session.zid()} listening on {', '.join(endpoints)}", file=sys.stderr)
    try:
        while not stop.wait(0.1):
            pass
    finally:
        session.close()
        print("router: stopped", file=sys.stderr)
    return 0
