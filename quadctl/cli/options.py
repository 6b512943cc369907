"""The option helpers and number types every subcommand shares, and the one-line usage
error: below the subcommands, so imports run one way (main → subcommands → options)."""

from __future__ import annotations

import argparse
import math
import os
import sys

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the user: one line on stderr, exit status 2."""


class Parser(argparse.ArgumentParser):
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
    p.add_argument("--out", metavar="DIR", help="write record.npy, flight.mcap and plots here")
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
    """A progress callback (t, duration) of simulated seconds: a tqdm bar when stderr is a
    terminal, else a plain line per 5 s (what logs and the tests read)."""
    if sys.stderr.isatty():
        return progress_bar(label, "s", "{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s "
                            "[{elapsed}<{remaining}]")  # fmt: skip

    def report(t: float, duration: float) -> None:
        if round(t) % 5 == 0 or t >= duration - 1e-9:
            print(
                f"{label}: t = {t:.1f} / {duration:.1f} s ({100.0 * t / duration:.0f} %)",
                file=sys.stderr,
                flush=True,
            )

    return report


def progress_bar(label: str, unit: str, bar_format: str | None = None):
    """A callback (done, total) drawing a tqdm bar on stderr, closed when done reaches
    total (done may start above 0: a resumed campaign)."""
    from tqdm import tqdm

    bar = None

    def report(done: float, total: float) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=label, unit=unit, file=sys.stderr, dynamic_ncols=True,
                       bar_format=bar_format)  # fmt: skip
        bar.update(done - bar.n)
        if done >= total - 1e-9:
            bar.close()

    return report


def emit_metrics(metrics: dict, as_json: bool, header: str) -> None:
    from quadctl.metrics import format_metrics
    from quadctl.reports import json_text

    text = json_text(metrics) if as_json else format_metrics(metrics, header)
    try:
        print(text, flush=True)
    except BrokenPipeError:  # the reader (e.g. `up`, interrupted) has gone: nothing to tell
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # as the docs advise


def flight_volume(text: str):
    """`XMAX,YMAX,ZMIN,ZMAX` in metres -> bridge.schemas.FlightVolume."""
    from quadctl.commands import FlightVolume

    try:
        return FlightVolume(*(float(p) for p in text.split(",")))
    except (TypeError, ValueError) as exc:
        raise argparse.ArgumentTypeError(
            f"expected XMAX,YMAX,ZMIN,ZMAX with 0 < XMAX, 0 < YMAX, ZMIN < ZMAX: {exc}"
        ) from None
