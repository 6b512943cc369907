"""The `quadctl` command line (SPEC §6): the parser of every subcommand, `simulate` and
`report`, and `main`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from quadctl.cli import controller, impair, plant, router, secure, up
from quadctl.cli.campaign import add_campaign_commands, add_replay_options
from quadctl.cli.client import add_client_parsers
from quadctl.cli.options import (
    EXIT_USAGE,
    Parser,
    UsageError,
    add_flight_options,
    emit_metrics,
    load_flight_params,
    progress_printer,
)
from quadctl.params import GAIN_PRESETS, ConfigError


def cmd_simulate(args) -> int:
    from quadctl.flight_log import MCAP_FILE, write_mcap
    from quadctl.offline.report import draw_report
    from quadctl.offline.simulate import RunSettings, fly_offline
    from quadctl.record import load

    if args.campaign is not None:
        from quadctl.cli.campaign import replay

        return replay(args)
    if args.run is not None:
        raise UsageError("--run replays a run of a --campaign SPEC.toml")
    from quadctl import compiled

    compiled.load(lambda text: print(f"simulate: {text}", file=sys.stderr, flush=True))
    from quadctl.control.laws import build_law

    vehicle, gains = load_flight_params(args)
    law = build_law(args.controller, vehicle, gains)
    settings = RunSettings(args.scenario, args.seed, args.duration, args.substeps)
    result = fly_offline(vehicle, None, settings, progress_printer("simulate"), law=law)
    if args.out:
        result.recorder.save(
            args.out,
            scenario=args.scenario,
            seed=args.seed,
            gains=args.gains or "shipped",
            controller=args.controller,
            dt=1.0 / gains.control_rate,
            source="simulate",
        )
        plots = draw_report(args.out)
        write_mcap(args.out, load(args.out), result.metrics)
        print(f"record, {MCAP_FILE} and {len(plots)} plots written to {args.out}",
              file=sys.stderr)  # fmt: skip
    header = (
        f"scenario {args.scenario}, seed {args.seed}, controller {args.controller}, gains "
        f"{args.gains or 'shipped'}, {args.duration:g} s offline at {gains.control_rate:g} Hz"
    )
    emit_metrics(result.metrics, args.json, header)
    return 0


def cmd_report(args) -> int:
    from quadctl.offline.report import draw_report
    from quadctl.record import RECORD_FILE

    directory = Path(args.dir)
    if not (directory / RECORD_FILE).is_file():
        raise UsageError(f"{directory}: no {RECORD_FILE} here (write one with --out)")
    for path in draw_report(directory):
        print(path)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="quadctl",
        description="MAVLink SITL quadrotor flight controller: the backstepping / integral "
        "sliding mode controller of Almakhles (IEEE Access 2019).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True

    p = sub.add_parser(
        "simulate",
        help="fly a scenario offline, in one process",
        description="Fly the paper's helix in one process (no network) and "
        "print the metrics of SPEC §3.",
    )
    add_flight_options(p)
    add_replay_options(p)
    p.set_defaults(func=cmd_simulate, gains=None)

    p = sub.add_parser(
        "report",
        help="draw the plots of a recorded run",
        description="Draw PNG plots like the paper's figures 3-5 from DIR/record.npy.",
    )
    p.add_argument("dir", metavar="DIR", help="directory holding record.npy")
    p.set_defaults(func=cmd_report)

    for command in (plant, controller, up, router, impair, secure):
        command.add_parser(sub)
    add_campaign_commands(sub)
    add_client_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from bridge.zenoh_link import ZenohConfigError
    from quadctl.processes import die_with_parent, ignore_stop_signals, whole_lines_on_stderr

    die_with_parent()
    whole_lines_on_stderr()

    parser = build_parser()
    args = parser.parse_args(argv)
    gains = None if getattr(args, "campaign", None) else getattr(args, "gains", None)
    if gains not in (None, *GAIN_PRESETS) and not Path(gains).exists():
        parser.exit(
            EXIT_USAGE,
            f"quadctl: error: --gains: {args.gains}: not 'paper', 'tuned' or an existing file\n",
        )
    try:
        return args.func(args)
    except (ConfigError, UsageError, ZenohConfigError) as exc:
        print(f"quadctl: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("quadctl: interrupted", file=sys.stderr)
        return 130
    finally:
        ignore_stop_signals()
