"""`quadctl router`: a zenoh router for fleets and secured setups."""

from __future__ import annotations

from quadctl.cli.daemon_options import add_cpu


def cmd_router(args) -> int:
    from quadctl.processes import pin_to_cpu
    from quadctl.zenoh_router import run_router

    if args.cpu is not None:  # before the session: its threads too
        pin_to_cpu(args.cpu)
    return run_router(args.listen, args.zenoh_config)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "router",
        help="a zenoh router (for setups across containers or hosts)",
        description="Run a zenoh session in router mode until SIGINT/SIGTERM, so controllers "
        "and senders on other hosts can meet through it (SPEC §5).",
    )
    p.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="zenoh endpoint to listen on, repeatable (default tcp/0.0.0.0:7447, or the config's)",
    )
    p.add_argument(
        "--zenoh-config",
        metavar="FILE.json5",
        help="the router's zenoh configuration (TLS, user/password, ACL: the router.json5 "
        "of `quadctl secure init`); file names in it are relative to it",
    )
    add_cpu(p, "the router (all its threads)")
    p.set_defaults(func=cmd_router)
