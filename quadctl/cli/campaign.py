"""`quadctl campaign`, `quadctl tune` and the replay of one run (`simulate --campaign`).

Argument definitions import the standard library only; each command imports its
machinery when it runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from quadctl.cli.options import UsageError, non_negative_int, progress_bar


def _executor(args):
    from quadctl.campaign.runner import Executor

    return Executor(workers=args.workers, ray=args.ray)


def _add_execution(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--workers",
        type=non_negative_int,
        default=0,
        metavar="N",
        help="local worker processes (default 0: one per core); with --ray local, the "
        "CPUs of the Ray instance started",
    )
    p.add_argument(
        "--ray",
        metavar="local|auto|ADDRESS",
        help="run on Ray instead (pip install -e '.[cluster]'): 'local' starts an instance "
        "here, 'auto' joins the cluster this machine belongs to, ADDRESS joins that one; "
        "the table is the local run's, row for row",
    )


def cmd_campaign(args) -> int:
    from quadctl.campaign.runner import CampaignError, run_campaign, stderr_say
    from quadctl.campaign.spec import load_spec
    from quadctl.campaign.summary import draw_campaign, format_summary, summarise

    spec = load_spec(args.spec)
    out = Path(args.out)
    try:
        bar = progress_bar("campaign", "run") if sys.stderr.isatty() else None
        rows = run_campaign(spec, out, _executor(args), stderr_say, progress=bar)
    except CampaignError as exc:
        raise UsageError(str(exc)) from None
    summary = summarise(spec, rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    plots = draw_campaign(spec, rows, out)
    print(
        f"campaign: {len(rows)} runs in {out / 'runs.csv'}, summary in {out / 'summary.json'}, "
        f"{len(plots)} plots",
        file=sys.stderr,
    )
    print(json.dumps(summary) if args.json else format_summary(summary), flush=True)
    return 0


def replay(args) -> int:
    """`simulate --campaign SPEC --run I [--gains NAME]`: run I alone, its table row."""
    from quadctl.campaign.runner import fly_run
    from quadctl.campaign.spec import load_spec

    spec = load_spec(args.campaign)
    gains = args.gains or spec.gains[0]
    if gains not in spec.gains:
        raise UsageError(f"--gains {gains}: not a gain set of {args.campaign} "
                         f"({', '.join(spec.gains)})")  # fmt: skip
    if args.run is None or not 0 <= args.run < spec.runs:
        raise UsageError(f"--run: give a run of the campaign, 0 to {spec.runs - 1}")
    row = fly_run(spec.path, gains, args.run)
    if args.json:
        print(json.dumps(row), flush=True)
    else:
        print("\n".join(f"{k:28s} {v}" for k, v in row.items()), flush=True)
    return 0


def cmd_tune(args) -> int:
    from quadctl.campaign.runner import CampaignError
    from quadctl.campaign.spec import load_spec
    from quadctl.campaign.tune import TuneError, tune

    spec = load_spec(args.spec)
    try:
        result = tune(spec, Path(args.out), _executor(args), args.trials)
    except (CampaignError, TuneError) as exc:
        raise UsageError(str(exc)) from None
    print(json.dumps(result) if args.json else result["text"], flush=True)
    return 0


def add_campaign_commands(sub) -> None:
    p = sub.add_parser(
        "campaign",
        help="fly a Monte-Carlo campaign of seeded offline runs",
        description="Fly every run of a campaign spec (scenario × seeds × dispersions × "
        "gain sets; see the README's Campaigns section) on all local cores or on Ray, "
        "writing OUT/runs.csv as runs finish (started again, it skips what is done), then "
        "OUT/summary.json and the plots. Progress on stderr.",
    )
    p.add_argument("spec", metavar="SPEC.toml", help="the campaign spec")
    p.add_argument("--out", required=True, metavar="DIR", help="where the table, summary "
                   "and plots go (one campaign per DIR)")  # fmt: skip
    _add_execution(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=cmd_campaign)

    p = sub.add_parser(
        "tune",
        help="search the gains that do best over a campaign (optuna)",
        description="A gain search (optuna TPE or CMA-ES) whose objective is a statistic "
        "of the spec's campaign ([tune] table: the search space, the objective, a minimum "
        "success rate); the study is stored in OUT/study.sqlite3 (started again, it "
        "resumes), each trial's runs in OUT/trials/, the best gains in OUT/best_gains.toml "
        "(usable with --gains).",
    )
    p.add_argument("spec", metavar="SPEC.toml", help="the campaign spec, with its [tune] table")
    p.add_argument("--out", required=True, metavar="DIR", help="the study's directory")
    p.add_argument(
        "--trials",
        type=non_negative_int,
        metavar="N",
        help="trials to add in this session (default the spec's tune.trials)",
    )
    _add_execution(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.set_defaults(func=cmd_tune)


def add_replay_options(p: argparse.ArgumentParser) -> None:
    """`simulate --campaign SPEC --run I`: one run of a campaign alone."""
    p.add_argument(
        "--campaign",
        metavar="SPEC.toml",
        help="replay run --run of this campaign alone (with --gains one of its gain sets, "
        "default its first): prints its table row, identical to the campaign's",
    )
    p.add_argument("--run", type=non_negative_int, metavar="I", help="with --campaign: the run")
