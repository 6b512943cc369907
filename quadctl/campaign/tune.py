"""`quadctl tune`: a gain search (optuna) whose objective is a campaign statistic.

```toml
[tune]
trials = 64                 # trials of a session (--trials overrides; default 64)
runs = 500                  # runs of the campaign per trial (its first ones; default 500)
sampler = "tpe"             # or "cmaes"
base = "tuned"              # the gain set whose other values the trials keep: any law's
                            # ("tuned", "pid", "se3", "pid:FILE"); the search, its gains
objective = "p95:peak_error_m"   # pXX or max of a summary metric, minimised
min_success_rate = 0.99     # a trial whose success rate's Wilson 95 % lower bound is below
                            # it is penalised by the shortfall
[tune.search]               # gain = [low, high] (a vector gain: its three axes alike)
beta_outer = [0.0, 1.0]
boundary_outer = [0.001, 0.2]
```

The study lives in DIR/study.sqlite3 (optuna's RDB storage): a session started again adds
trials to it. Each trial's gains are written to DIR/trials/<n>.toml and flown as a
campaign of its own in DIR/trials/<n>/ through the same executor (local or Ray), so every
trial can be inspected and its runs replayed. The best trial's gains go to
DIR/best_gains.toml, usable with --gains (and --controller LAW for a baseline): every law
is tuned by the same search, budget and objective (`campaigns/tune_*.toml`, issue 12).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

from quadctl.campaign.runner import Executor, run_campaign
from quadctl.campaign.spec import CampaignSpec
from quadctl.campaign.summary import summarise
from quadctl.control.laws import BSMC, law_module, load_law_gains_of
from quadctl.params import Gains

TUNE_KEYS = ("trials", "runs", "sampler", "base", "objective", "min_success_rate", "search",
             "seed")  # fmt: skip
SAMPLERS = ("tpe", "cmaes")
STATISTICS = ("p50", "p95", "p99", "max")
PENALTY = 1000.0  # objective added per unit of success rate short of the minimum
#: The default budget: enough vehicles a trial that a 99 % floor is judged on its Wilson
#: lower bound (500 runs, 5 failures: 97.7 %; 0 failures: 99.2 %), and trials enough for
#: TPE to leave its random start-up (10 trials) well behind.
DEFAULT_TRIALS = 64
DEFAULT_RUNS = 500
STUDY = "quadctl-tune"


class TuneError(Exception):
    """A [tune] table that cannot be used (one line naming the key)."""


@dataclasses.dataclass(frozen=True)
class TuneSpec:
    trials: int
    runs: int
    sampler: str
    base: str
    statistic: str
    metric: str
    min_success_rate: float
    search: dict[str, tuple[float, float]]
    seed: int


def tune_spec(spec: CampaignSpec) -> TuneSpec:
    where = f"{spec.path}: tune"
    t = spec.tune
    if not t:
        raise TuneError(f"{where}: missing table [tune]")
    for key in t:
        if key not in TUNE_KEYS:
            raise TuneError(f"{where}.{key}: unknown key (known: {', '.join(TUNE_KEYS)})")
    objective = t.get("objective", "p95:peak_error_m")
    statistic, _, metric = str(objective).partition(":")
    if statistic not in STATISTICS or not metric:
        raise TuneError(
            f"{where}.objective: expected STAT:METRIC with STAT one of "
            f"{', '.join(STATISTICS)}, e.g. p95:peak_error_m, got {objective!r}"
        )
    sampler = t.get("sampler", "tpe")
    if sampler not in SAMPLERS:
        raise TuneError(f"{where}.sampler: expected one of {', '.join(SAMPLERS)}, got {sampler!r}")
    search = t.get("search", {})
    if not isinstance(search, dict) or not search:
        raise TuneError(f"{where}.search: expected a table of gain = [low, high]")
    base = t.get("base", spec.gains[0])
    law, _ = spec.controller_of(str(base))
    known = {f.name: f for f in dataclasses.fields(law_gains_class(law))}
    space = {}
    for name, bounds in search.items():
        if name not in known or name == "control_rate":
            raise TuneError(
                f"{where}.search.{name}: not a gain of {law} that can be searched "
                f"(known: {', '.join(k for k in known if k != 'control_rate')})"
            )
        numbers = isinstance(bounds, list) and all(
            isinstance(b, int | float) and not isinstance(b, bool) for b in bounds
        )
        ok = numbers and len(bounds) == 2
        if not ok or not bounds[0] < bounds[1]:
            raise TuneError(f"{where}.search.{name}: expected [low, high] with low < high")
        space[name] = (float(bounds[0]), float(bounds[1]))
    runs = t.get("runs", min(DEFAULT_RUNS, spec.runs))
    trials = t.get("trials", DEFAULT_TRIALS)
    for key, value in (("runs", runs), ("trials", trials)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise TuneError(f"{where}.{key}: expected an integer >= 1, got {value!r}")
    if runs > spec.runs:
        raise TuneError(f"{where}.runs: {runs} is more than the campaign's {spec.runs}")
    rate = t.get("min_success_rate", 0.0)
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0 <= rate <= 1:
        raise TuneError(f"{where}.min_success_rate: expected a number in [0, 1], got {rate!r}")
    seed = t.get("seed", spec.seed)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise TuneError(f"{where}.seed: expected an integer, got {seed!r}")
    return TuneSpec(trials, runs, sampler, str(base), statistic, metric, float(rate), space, seed)


def law_gains_class(law: str) -> type:
    """The gains dataclass of law `law` (`Gains` for bsmc)."""
    return Gains if law == BSMC else law_module(law).GAINS


def gains_toml(gains) -> str:
    """A gains file of every value (loadable with --gains, exactly these values)."""
    lines = ["# written by quadctl tune"]
    for f in dataclasses.fields(gains):
        v = getattr(gains, f.name)
        if isinstance(v, tuple):
            text = "[" + ", ".join(repr(float(x)) for x in v) + "]"
        else:
            text = repr(float(v))
        lines.append(f"{f.name} = {text}")
    return "\n".join(lines) + "\n"


def _trial_gains(base, values: dict[str, float]):
    changes = {}
    for name, value in values.items():
        current = getattr(base, name)
        changes[name] = (value, value, value) if isinstance(current, tuple) else value
    return dataclasses.replace(base, **changes)


def objective_value(summary: dict, gains_name: str, t: TuneSpec) -> tuple[float, float, float]:
    """(objective, statistic, success rate) of one trial's campaign. The success rate
    judged against the floor is the Wilson 95 % lower bound of the passed share, not the
    share itself: a trial of n vehicles passes a floor r only if it has shown it."""
    s = summary["gain_sets"][gains_name]
    stats = s["metrics"].get(t.metric)
    if t.metric not in s["metrics"]:
        raise TuneError(f"tune.objective: unknown metric {t.metric!r} "
                        f"(known: {', '.join(s['metrics'])})")  # fmt: skip
    value = math.inf if stats is None else stats[t.statistic]
    rate = s["success_ci95"][0]
    shortfall = max(0.0, t.min_success_rate - rate)
    objective = value + PENALTY * shortfall if math.isfinite(value) else PENALTY * (1 + shortfall)
    return objective, value, rate


def fly_again(study) -> int:
    """Trials a dead process left RUNNING (one tune process flies a DIR at a time): each
    marked failed, never a result, and its parameters queued to fly first. How many."""
    from optuna.trial import TrialState

    stale = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    for trial in stale:
        study.tell(trial.number, state=TrialState.FAIL)
        study.enqueue_trial(trial.params, skip_if_exists=False)
    return len(stale)


def tune(spec: CampaignSpec, out: Path, executor: Executor, trials: int | None = None) -> dict:
    import optuna

    t = tune_spec(spec)
    out.mkdir(parents=True, exist_ok=True)
    (out / "trials").mkdir(exist_ok=True)
    law, gains_arg = spec.controller_of(t.base)
    base = load_law_gains_of(law, gains_arg, spec.scenario)
    sampler = (
        optuna.samplers.TPESampler(seed=t.seed)
        if t.sampler == "tpe"
        else optuna.samplers.CmaEsSampler(seed=t.seed)
    )
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = f"sqlite:///{(out / 'study.sqlite3').resolve()}"
    study = optuna.create_study(study_name=STUDY, storage=storage, sampler=sampler,
                                direction="minimize", load_if_exists=True)  # fmt: skip
    stale = fly_again(study)
    if stale:
        print(f"tune: {stale} trial(s) left running by a process that died: marked failed, "
              "flown again first", file=sys.stderr, flush=True)  # fmt: skip
    count = t.trials if trials is None else trials

    def evaluate(trial: optuna.Trial) -> float:
        values = {name: trial.suggest_float(name, lo, hi) for name, (lo, hi) in t.search.items()}
        gains = _trial_gains(base, values)
        path = out / "trials" / f"{trial.number}.toml"
        path.write_text(gains_toml(gains))
        name = str(path.resolve()) if law == BSMC else f"{law}:{path.resolve()}"
        trial_spec = dataclasses.replace(spec, gains=(name,))
        rows = run_campaign(trial_spec, out / "trials" / str(trial.number), executor,
                            runs=t.runs)  # fmt: skip
        objective, value, rate = objective_value(summarise(trial_spec, rows), name, t)
        trial.set_user_attr("statistic", value)
        trial.set_user_attr("success_lower_bound", rate)  # Wilson 95 %
        trial.set_user_attr("gains_file", name)
        print(
            f"tune: trial {trial.number}: {t.statistic} {t.metric} {value:.6g}, success ≥ "
            f"{100 * rate:.2f} % (Wilson 95 %) -> objective {objective:.6g}",
            file=sys.stderr,
            flush=True,
        )
        return objective

    if count:
        study.optimize(evaluate, n_trials=count)
    best = study.best_trial
    best_file = out / "best_gains.toml"
    best_gains = _trial_gains(base, best.params)
    best_file.write_text(gains_toml(best_gains))
    done = [tr for tr in study.trials if tr.state == optuna.trial.TrialState.COMPLETE]
    text = (
        f"tune: {len(done)} trials in {out / 'study.sqlite3'}; best: trial {best.number}, "
        f"{t.statistic} {t.metric} {best.user_attrs['statistic']:.6g}, success ≥ "
        f"{100 * best.user_attrs['success_lower_bound']:.2f} % (Wilson 95 %), gains "
        + ", ".join(f"{k} = {v:.6g}" for k, v in best.params.items())
        + f"; written to {best_file}"
    )
    return {
        "trials": len(done),
        "best_trial": best.number,
        "objective": best.value,
        "statistic": best.user_attrs["statistic"],
        "success_lower_bound": best.user_attrs["success_lower_bound"],
        "params": best.params,
        "best_gains": str(best_file),
        "text": text,
    }
