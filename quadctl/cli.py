"""The `quadctl` command line (SPEC §6)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from quadctl.params import GAIN_PRESETS, ConfigError

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the user: one line on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)  # `--vehicle` must never mean `--vehicle-file`
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # one clear line, not usage + traceback
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def _number(cast, minimum, inclusive: bool, words: str):
    """An argparse type: a finite `cast` number above (or at) `minimum`."""

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            kind = "an integer" if cast is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}") from None
        if not math.isfinite(value) or value < minimum or (value == minimum and not inclusive):
            raise argparse.ArgumentTypeError(f"must be {words}, got {text!r}")
        return value

    return parse


positive_float = _number(float, 0.0, False, "a positive number")
non_negative_float = _number(float, 0.0, True, "a finite number >= 0")
positive_int = _number(int, 1, True, ">= 1")
non_negative_int = _number(int, 0, True, ">= 0")


def port_number(text: str) -> int:
    """An argparse type: a TCP/UDP port, 0 (any free one) to 65535."""
    value = non_negative_int(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"must be a port 0-65535, got {text!r}")
    return value


def add_vehicle_file(p: argparse.ArgumentParser, alias: bool = False) -> None:
    """`--vehicle-file`; `simulate`, which has no zenoh vehicle name, also takes `--vehicle`."""
    names = ("--vehicle-file", "--vehicle") if alias else ("--vehicle-file",)
    p.add_argument(
        *names,
        dest="vehicle_file",
        metavar="FILE",
        help="vehicle TOML (default: Table 1 of the paper, shipped)",
    )


def add_scenario(
    p: argparse.ArgumentParser, what: str = "1 no disturbance, 2 white noise, 3 wind gusts"
) -> None:
    p.add_argument(
        "--scenario",
        type=int,
        choices=(1, 2, 3),
        default=1,
        help=f"section IV scenario: {what} (default 1)",
    )


def add_gains(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--gains",
        metavar="paper|tuned|FILE",
        help="controller gains: 'paper' = Table 2 for the scenario's case, "
        "'tuned' = quadctl's set (default), or a TOML file; with --controller pid|se3 a "
        "TOML file of that law's (default quadctl/data/gains_<law>.toml)",
    )


def add_controller(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--controller",
        default="bsmc",
        metavar="bsmc|pid|se3",
        help="the control law: bsmc, the paper's cascade (default); pid, a PX4-style "
        "cascade; se3, Lee et al.'s geometric controller",
    )


def add_substeps(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--substeps",
        type=positive_int,
        default=1,
        help="RK4 substeps per control period (default 1)",
    )


def add_flight_options(p: argparse.ArgumentParser) -> None:
    """The options of `simulate`."""
    add_scenario(p)
    p.add_argument("--seed", type=int, default=0, help="disturbance seed (default 0)")
    p.add_argument(
        "--duration",
        type=positive_float,
        default=30.0,
        metavar="S",
        help="simulated seconds (default 30, as in the paper)",
    )
    add_vehicle_file(p, alias=True)
    add_gains(p)
    add_controller(p)
    add_substeps(p)
    p.add_argument("--out", metavar="DIR", help="write record.npz and plots here")
    p.add_argument(
        "--json", action="store_true", help="print the metrics as one JSON object on stdout"
    )


def load_flight_params(args):
    """The vehicle and the gains of --controller (default bsmc: --gains, default tuned)."""
    from quadctl.control.laws import BSMC, load_law_gains_of
    from quadctl.params import load_vehicle

    vehicle = load_vehicle(args.vehicle_file)
    law = getattr(args, "controller", BSMC)
    if law == BSMC:
        args.gains = args.gains or "tuned"
    return vehicle, load_law_gains_of(law, args.gains, args.scenario)


def progress_printer(label: str):
    """A progress callback: a rewritten line on a terminal, a line per 5 s otherwise."""
    tty = sys.stderr.isatty()

    def report(t: float, duration: float) -> None:
        pct = 100.0 * t / duration
        if tty:
            end = "\n" if t >= duration - 1e-9 else ""
            print(
                f"\r{label}: t = {t:6.1f} / {duration:.1f} s ({pct:3.0f} %)",
                end=end,
                file=sys.stderr,
                flush=True,
            )
        elif round(t) % 5 == 0 or t >= duration - 1e-9:
            print(
                f"{label}: t = {t:.1f} / {duration:.1f} s ({pct:.0f} %)",
                file=sys.stderr,
                flush=True,
            )

    return report


def emit_metrics(metrics: dict, as_json: bool, header: str) -> None:
    from quadctl.offline.metrics import format_metrics

    text = json.dumps(metrics) if as_json else format_metrics(metrics, header)
    try:
        print(text, flush=True)
    except BrokenPipeError:  # the reader (e.g. `up`, interrupted) has gone: nothing to tell
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # as the docs advise


def cmd_simulate(args) -> int:
    from quadctl.flight_log import MCAP_FILE, write_mcap
    from quadctl.offline.report import draw_report
    from quadctl.offline.simulate import RunSettings, fly_offline
    from quadctl.record import load

    if args.campaign is not None:
        from quadctl.campaign.commands import replay

        return replay(args)
    if args.run is not None:
        raise UsageError("--run replays a run of a --campaign SPEC.toml")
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
    parser = _Parser(
        prog="quadctl",
        description="MAVLink SITL quadrotor flight controller: the backstepping / integral "
        "sliding mode controller of Almakhles (IEEE Access 2019).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser(
        "simulate",
        help="fly a scenario offline, in one process",
        description="Fly the paper's helix in one process (no network) and "
        "print the metrics of SPEC §3.",
    )
    add_flight_options(p)
    from quadctl.campaign.commands import add_campaign_commands, add_replay_options

    add_replay_options(p)
    p.set_defaults(func=cmd_simulate, gains=None)

    p = sub.add_parser(
        "report",
        help="draw the plots of a recorded run",
        description="Draw PNG plots like the paper's figures 3-5 from DIR/record.npz.",
    )
    p.add_argument("dir", metavar="DIR", help="directory holding record.npz")
    p.set_defaults(func=cmd_report)

    from quadctl.sitl_commands import add_sitl_commands  # here: it imports this module

    add_sitl_commands(sub)
    add_campaign_commands(sub)
    from quadctl.client import add_client_parsers

    add_client_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from bridge.zenoh_link import ZenohConfigError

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
