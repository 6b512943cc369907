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


def run_router(listen: list[str] | None) -> int:
    """Serve until SIGINT/SIGTERM; exit status 2 when the session cannot open."""
    import zenoh

    endpoints = tuple(listen) if listen else DEFAULT_LISTEN
    try:
        session = zenoh.open(router_config(endpoints))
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
