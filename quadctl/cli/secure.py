"""`quadctl secure`: the keys, certificates and configurations of a secured setup."""

from __future__ import annotations

from quadctl.cli.options import (
    UsageError,
)


def cmd_secure_init(args) -> int:
    from quadctl.secure import DEFAULT_CONNECT, SecureInitError, init, usage

    try:
        init(args.dir, args.host or [], args.listen, args.connect or [DEFAULT_CONNECT], args.force)
    except SecureInitError as exc:
        raise UsageError(str(exc)) from None
    print(usage(args.dir))
    return 0


def add_parser(sub) -> None:
    from quadctl.secure import DEFAULT_CONNECT, DEFAULT_LISTEN

    p = sub.add_parser(
        "secure",
        help="make the keys, certificates and configs of a secured setup",
        description="Security setup (SPEC §7): `secure init DIR` writes a MAVLink 2 signing "
        "key, a certificate authority with a certificate for each zenoh role (router, "
        "controller, sender, watcher), the router's passwords and the zenoh configurations "
        "(TLS with mutual authentication, user/password, ACL), every file 0600.",
    )
    actions = p.add_subparsers(dest="action", metavar="ACTION", parser_class=type(p))
    actions.required = True
    q = actions.add_parser("init", help="write a secured setup into DIR")
    q.add_argument("dir", metavar="DIR")
    q.add_argument(
        "--host",
        action="append",
        metavar="NAME",
        help="a further host name or address the certificates are valid for, repeatable "
        "(e.g. the router's container name); localhost and 127.0.0.1 always are",
    )
    q.add_argument(
        "--listen",
        default=DEFAULT_LISTEN,
        metavar="ENDPOINT",
        help=f"where the router listens (default {DEFAULT_LISTEN})",
    )
    q.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"where the clients find the router, repeatable: tried in order (default "
        f"{DEFAULT_CONNECT})",
    )
    q.add_argument("--force", action="store_true", help="replace an existing setup in DIR")
    q.set_defaults(func=cmd_secure_init)
