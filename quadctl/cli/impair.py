"""`quadctl impair`: a UDP proxy that impairs a link (loss, delay, reordering, outages)."""

from __future__ import annotations

import argparse
import signal
import sys
import time

from quadctl.cli.options import (
    UsageError,
    non_negative_float,
    positive_float,
)


def udp_address(text: str) -> tuple[str, int]:
    """`HOST:PORT` -> (host, port)."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not host or not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, number


def probability(text: str) -> float:
    """`0.05` or `5%` -> 0.05."""
    percent = text.endswith("%")
    try:
        value = float(text[:-1] if percent else text) / (100.0 if percent else 1.0)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a fraction or a percentage, got {text!r}"
        ) from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be between 0 and 1 (0 % and 100 %), got {text!r}")
    return value


def outage(text: str) -> tuple[float, float]:
    """`START:DURATION` in seconds -> (start, duration)."""
    start, _, duration = text.partition(":")
    try:
        a, d = float(start), float(duration)
    except ValueError:
        a = d = -1.0
    if not (a >= 0.0 and d > 0.0):
        raise argparse.ArgumentTypeError(f"expected START:DURATION in seconds, got {text!r}")
    return a, d


def cmd_impair(args) -> int:
    from bridge.impair import Impairment, LinkImpairer

    try:
        impairment = Impairment(
            args.loss,
            args.duplicate,
            args.latency_ms / 1000.0,
            args.jitter_ms / 1000.0,
            tuple(args.outage or ()),
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        proxy = LinkImpairer(args.listen, args.to, impairment, args.seed)
    except OSError as exc:
        raise UsageError(f"--listen {args.listen[0]}:{args.listen[1]}: {exc.strerror}") from None
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: proxy.stop())
    host, port = proxy.listen
    print(
        f"impair: {host}:{port} <-> {args.to[0]}:{args.to[1]}, {impairment.describe()}, "
        f"seed {args.seed}",
        file=sys.stderr,
        flush=True,
    )
    until = None if args.duration is None else time.perf_counter() + args.duration
    try:
        proxy.run(until)
    finally:
        proxy.close()
        print(proxy.summary(), file=sys.stderr, flush=True)
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser(
        "impair",
        help="a bad UDP link on purpose: loss, duplicates, delay, reordering, outages",
        description="Forward UDP datagrams between a client (e.g. the controller, pointed at "
        "--listen with --plant udpout:HOST:PORT) and --to (e.g. the plant), losing, "
        "duplicating and delaying each one at random (seeded; each direction on its own), "
        "so a flight can be rehearsed on a bad link. Runs until SIGINT/SIGTERM or --duration "
        "and ends with a summary line of what it did.",
    )
    p.add_argument(
        "--listen", type=udp_address, required=True, metavar="HOST:PORT", help="clients send here"
    )
    p.add_argument(
        "--to", type=udp_address, required=True, metavar="HOST:PORT", help="forward to here"
    )
    p.add_argument(
        "--loss", type=probability, default=0.0, metavar="P", help="drop probability (0.05 or 5%%)"
    )
    p.add_argument(
        "--duplicate",
        type=probability,
        default=0.0,
        metavar="P",
        help="probability that a datagram is sent twice",
    )
    p.add_argument(
        "--latency-ms",
        type=non_negative_float,
        default=0.0,
        metavar="MS",
        help="constant one-way delay, each way (default 0)",
    )
    p.add_argument(
        "--jitter-ms",
        type=non_negative_float,
        default=0.0,
        metavar="MS",
        help="extra delay uniform in [0, MS] per datagram: reorders datagrams closer than "
        "that (default 0)",
    )
    p.add_argument(
        "--outage",
        type=outage,
        action="append",
        metavar="START:DURATION",
        help="drop everything, both ways, for DURATION s from START s after the first "
        "datagram (repeatable)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the random decisions (default 0)")
    p.add_argument(
        "--duration", type=positive_float, metavar="S", help="stop after S wall-clock seconds"
    )
    p.set_defaults(func=cmd_impair)
