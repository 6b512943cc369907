"""Campaigns (issue 11): strict specs, reproducible draws, identical tables, replays,
resume after SIGKILL, and a tune study that resumes from its SQLite file."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from sitl_harness import CLI

from quadctl.campaign.runner import fly_run
from quadctl.campaign.spec import dispersed_vehicle, load_spec
from quadctl.campaign.summary import wilson
from quadctl.offline.simulate import RunSettings, Sensing, Sensor, fly_offline
from quadctl.params import ConfigError, load_gains, load_vehicle
from quadctl.state import VehicleState

SPEC = """\
[campaign]
seed = 11
runs = {runs}
scenario = 3
duration = 10.5
gains = ["tuned", "paper"]
[criteria]
peak_error_max = 0.05
[dispersion.mass]
relative_uniform = 0.2
[dispersion.inertia]
relative_uniform = 0.3
[dispersion.motor_time_constant]
uniform = [0.0, 0.02]
[dispersion.position_noise]
normal = [0.001, 0.0003]
[dispersion.state_delay]
uniform = [0.0, 0.004]
"""


def write_spec(tmp_path: Path, runs: int = 8, extra: str = "", name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(SPEC.format(runs=runs) + extra)
    return path


def campaign(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, "campaign", *args], capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (("seed = 11", "seed = 11\nsead = 3"), "campaign.sead: unknown key"),
        (("[dispersion.mass]", "[dispersion.mas]"), "dispersion.mas: unknown dispersion"),
        (("relative_uniform = 0.2", "relative_uniform = 1.5"), "must be in [0, 1)"),
        (("uniform = [0.0, 0.02]", "uniform = [0.02, 0.0]"), "lo <= hi"),
        (("[dispersion.position_noise]\nnormal = [0.001, 0.0003]",
          "[dispersion.position_noise]\nrelative_uniform = 0.1"), "nominally 0"),
        (("[dispersion.inertia]\nrelative_uniform = 0.3", "[dispersion.inertia]\nuniform = [1, 2]"),
         "per axis"),
        (('gains = ["tuned", "paper"]', 'gains = ["tuned", "nope.toml"]'), "nope.toml"),
        (("scenario = 3", "scenario = 4"), "campaign.scenario"),
        (("runs = 8", "runs = 0"), "campaign.runs"),
        (("[criteria]", "[criterion]"), "criterion: unknown key"),
    ],
)  # fmt: skip
def test_a_bad_spec_is_one_line_naming_the_key(tmp_path, edit, words):
    spec = write_spec(tmp_path)
    spec.write_text(spec.read_text().replace(*edit))
    with pytest.raises(ConfigError, match=None) as caught:
        load_spec(spec)
    assert words in str(caught.value) and str(spec) in str(caught.value)
    done = campaign(str(spec), "--out", str(tmp_path / "out"))
    assert done.returncode == 2 and words in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_draws_are_reproducible_bounded_and_paired(tmp_path):
    spec = load_spec(write_spec(tmp_path, runs=200))
    nominal = load_vehicle()
    draws = [spec.draw(i, nominal) for i in range(200)]
    assert draws[17] == spec.draw(17, nominal)  # from (seed, index) alone
    assert draws[17] != draws[18]
    mass = np.array([d["mass"] for d in draws])
    assert np.all(np.abs(mass / nominal.mass - 1) <= 0.2) and mass.std() > 0.05 * nominal.mass
    ix = np.array([d["inertia_x"] for d in draws]) / nominal.inertia[0]
    iy = np.array([d["inertia_y"] for d in draws]) / nominal.inertia[1]
    assert np.all(np.abs(ix - 1) <= 0.3) and abs(np.corrcoef(ix, iy)[0, 1]) < 0.25  # own draws
    noise = np.array([d["position_noise"] for d in draws])
    assert np.all(np.abs(noise - 0.001) <= 3 * 0.0003 + 1e-15)
    lag = np.array([d["motor_time_constant"] for d in draws])
    assert lag.min() >= 0.0 and lag.max() <= 0.02
    v = dispersed_vehicle(nominal, draws[3])
    assert v.mass == draws[3]["mass"] and v.motors.time_constant == draws[3]["motor_time_constant"]
    assert v.inertia == (draws[3]["inertia_x"], draws[3]["inertia_y"], draws[3]["inertia_z"])
    assert v.thrust_coefficient == nominal.thrust_coefficient  # not dispersed: nominal


def test_the_sensor_delays_by_whole_periods_and_adds_seeded_noise():
    states = [VehicleState(0.002 * k, (k, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
              for k in range(10)]  # fmt: skip
    delayed = Sensor(Sensing(delay_steps=3))
    seen = [delayed(s) for s in states]
    assert [s.position[0] for s in seen] == [0, 0, 0, 0, 1, 2, 3, 4, 5, 6]
    noisy = [Sensor(Sensing(position_noise=0.01, seed=4))(states[5]) for _ in range(2)]
    assert noisy[0] == noisy[1] and noisy[0].position != states[5].position
    assert noisy[0].velocity == states[5].velocity


def test_a_nominal_run_is_todays_simulate():
    """No dispersion drawn: the campaign's run is the offline run of today, bit for bit."""
    vehicle, gains = load_vehicle(), load_gains("tuned", 3)
    today = fly_offline(vehicle, gains, RunSettings(scenario=3, seed=5, duration=2.0))
    again = fly_offline(vehicle, gains, RunSettings(scenario=3, seed=5, duration=2.0),
                        plant_vehicle=vehicle, sensing=Sensing())  # fmt: skip
    a, b = today.recorder.arrays(), again.recorder.arrays()
    assert np.array_equal(a["position"], b["position"]) and not again.diverged


def test_a_trial_passes_the_floor_only_on_its_wilson_lower_bound():
    """497 of 500 is 99.4 %, but shows only ≥ 98.6 % at 95 %: short of a 99 % floor, so
    penalised; 500 of 500 shows ≥ 99.2 %: not penalised."""
    from quadctl.campaign.tune import PENALTY, TuneSpec, objective_value

    t = TuneSpec(64, 500, "tpe", "tuned", "p95", "peak_error_m", 0.99, {}, 1)

    def summary(passed):
        return {"gain_sets": {"g": {"success_rate": passed / 500,
                                    "success_ci95": list(wilson(passed, 500)),
                                    "metrics": {"peak_error_m": {"p95": 0.02}}}}}  # fmt: skip

    objective, value, rate = objective_value(summary(497), "g", t)
    assert value == 0.02 and rate == wilson(497, 500)[0] < 0.99
    assert objective == pytest.approx(0.02 + PENALTY * (0.99 - rate))
    objective, _, rate = objective_value(summary(500), "g", t)
    assert rate > 0.99 and objective == 0.02


def test_a_killed_campaign_leaves_no_worker_behind(tmp_path):
    """SIGKILL to a campaign flying on a pool of 2 workers: the workers end with it."""
    from sitl_harness import descendants, wait_gone

    spec = write_spec(tmp_path, runs=200)
    proc = subprocess.Popen([*CLI, "campaign", str(spec), "--out", str(tmp_path / "out"),
                             "--workers", "2"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while len(workers) < 2 and time.monotonic() < deadline:
            workers = descendants(proc.pid)
            time.sleep(0.05)
        assert len(workers) >= 2
        proc.kill()
        proc.wait(30)
        assert not wait_gone(workers, 10.0)
    finally:
        proc.kill()
        for pid in wait_gone(workers, 0.0):  # (only if the test failed)
            os.kill(pid, signal.SIGKILL)


def test_wilson_interval():
    low, high = wilson(8, 10)
    assert abs(low - 0.4902) < 1e-4 and abs(high - 0.9433) < 1e-4
    assert wilson(0, 5)[0] == 0.0 and wilson(5, 5)[1] == 1.0


def test_same_spec_same_table_replays_and_resume_after_sigkill(tmp_path):
    """Two campaigns of one spec write byte-identical tables; a replayed run is its row; a
    campaign SIGKILLed mid-way and started again skips what it had and ends with the same
    table; the summary and the plots are written."""
    spec = write_spec(tmp_path, runs=10)
    first, second, killed = (tmp_path / n for n in ("first", "second", "killed"))
    done = campaign(str(spec), "--out", str(first), "--json")
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads(done.stdout)
    assert set(summary["gain_sets"]) == {"tuned", "paper"}
    assert "20/20 runs" in done.stderr  # progress
    for name in ("peak_error.png", "peak_error_cdf.png", "peak_error_vs_parameters.png"):
        assert (first / name).stat().st_size > 5000
    assert campaign(str(spec), "--out", str(second), "--workers", "1").returncode == 0
    table = (first / "runs.csv").read_bytes()
    assert table == (second / "runs.csv").read_bytes()
    rows = list(csv.DictReader((first / "runs.csv").open()))
    assert [(r["gains"], int(r["run"])) for r in rows] == [
        (g, i) for g in ("tuned", "paper") for i in range(10)
    ]
    tuned = summary["gain_sets"]["tuned"]
    assert tuned["passed"] == sum(r["passed"] == "true" for r in rows[:10])
    worst = tuned["worst"][0]
    replay = subprocess.run(
        [*CLI, "simulate", "--campaign", str(spec), "--run", str(worst["run"]), "--gains",
         "tuned", "--json"], capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert replay.returncode == 0, replay.stderr
    assert json.loads(replay.stdout) == rows[worst["run"]]
    assert worst["replay"].endswith(f"--run {worst['run']} --gains tuned --json")

    proc = subprocess.Popen([*CLI, "campaign", str(spec), "--out", str(killed), "--workers", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            path = killed / "runs.csv"
            if path.is_file() and path.read_text().count("\n") >= 5:  # header + 4 rows
                break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
    partial = (killed / "runs.csv").read_text().count("\n") - 1
    assert 4 <= partial < 20
    resumed = campaign(str(spec), "--out", str(killed))
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"{partial} of 20 runs already" in resumed.stderr
    assert (killed / "runs.csv").read_bytes() == table


def test_a_campaign_dir_holds_one_campaign(tmp_path):
    spec = write_spec(tmp_path, runs=2)
    out = tmp_path / "out"
    assert campaign(str(spec), "--out", str(out)).returncode == 0
    spec.write_text(spec.read_text().replace("seed = 11", "seed = 12"))
    again = campaign(str(spec), "--out", str(out))
    assert again.returncode == 2 and "another campaign" in again.stderr, again.stderr


def test_a_tune_study_killed_mid_trial_flies_that_trial_again(tmp_path):
    """SIGKILL while a trial flies: the study keeps it RUNNING; the next session marks it
    failed (never a result) and flies its parameters again, first."""
    import optuna

    extra = """
[tune]
trials = 3
runs = 40
objective = "p95:peak_error_m"
[tune.search]
beta_outer = [1.0, 4.0]
"""
    spec, out = write_spec(tmp_path, runs=40, extra=extra), tmp_path / "tune"
    proc = subprocess.Popen([*CLI, "tune", str(spec), "--out", str(out), "--workers", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not (out / "trials" / "1" / "runs.csv").is_file() and time.monotonic() < deadline:
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
    storage = f"sqlite:///{out / 'study.sqlite3'}"
    killed = optuna.load_study(study_name="quadctl-tune", storage=storage).trials[-1]
    assert killed.state == optuna.trial.TrialState.RUNNING
    again = subprocess.run([*CLI, "tune", str(spec), "--out", str(out), "--trials", "1",
                            "--workers", "1", "--json"], capture_output=True, text=True,
                           timeout=300)  # fmt: skip
    assert again.returncode == 0, again.stderr[-2000:]
    assert "left running by a process that died" in again.stderr
    trials = optuna.load_study(study_name="quadctl-tune", storage=storage).trials
    assert optuna.trial.TrialState.RUNNING not in [t.state for t in trials]
    assert trials[killed.number].state == optuna.trial.TrialState.FAIL
    assert trials[-1].state == optuna.trial.TrialState.COMPLETE
    assert trials[-1].params == killed.params


def test_a_tune_study_resumes_from_its_sqlite_file(tmp_path):
    """Two trials, then one more in a new session: the study in study.sqlite3 has three,
    and best_gains.toml flies with --gains."""
    import optuna

    extra = """
[tune]
trials = 2
runs = 2
objective = "p95:peak_error_m"
min_success_rate = 0.5
[tune.search]
beta_outer = [1.0, 4.0]
boundary_outer = [0.1, 1.0]
"""
    spec = write_spec(tmp_path, runs=4, extra=extra)
    out = tmp_path / "tune"
    first = subprocess.run([*CLI, "tune", str(spec), "--out", str(out), "--json"],
                           capture_output=True, text=True, timeout=300)  # fmt: skip
    assert first.returncode == 0, first.stderr[-2000:]
    assert json.loads(first.stdout)["trials"] == 2
    more = subprocess.run([*CLI, "tune", str(spec), "--out", str(out), "--trials", "1", "--json"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert more.returncode == 0, more.stderr[-2000:]
    result = json.loads(more.stdout)
    assert result["trials"] == 3
    study = optuna.load_study(study_name="quadctl-tune",
                              storage=f"sqlite:///{out / 'study.sqlite3'}")  # fmt: skip
    assert len(study.trials) == 3
    assert study.best_value == pytest.approx(result["objective"])
    best = load_gains(str(out / "best_gains.toml"), 3)
    assert best.beta_outer == pytest.approx(result["params"]["beta_outer"])
    flown = subprocess.run([*CLI, "simulate", "--scenario", "3", "--duration", "1", "--gains",
                            str(out / "best_gains.toml"), "--json"],
                           capture_output=True, text=True, timeout=120)  # fmt: skip
    assert flown.returncode == 0, flown.stderr
    # a trial's run replays from its own campaign directory's gains file
    trial_rows = list(csv.DictReader((out / "trials" / "0" / "runs.csv").open()))
    assert len(trial_rows) == 2
    assert fly_run(str(spec), "tuned", 0)["run"] == "0"


def test_a_baseline_is_tuned_by_the_same_search(tmp_path):
    """`[tune] base = "se3"`: the trials search Se3Gains (a BSMC gain is refused naming
    the law's), fly as `se3:FILE` gain sets, and best_gains.toml flies with
    `--controller se3 --gains`, its searched gain as reported."""
    from quadctl.control.laws import load_law_gains_of

    extra = """
[tune]
base = "se3"
trials = 2
runs = 2
[tune.search]
k_x = [20.0, 50.0]
"""
    spec = write_spec(tmp_path, runs=2, extra=extra)
    wrong = write_spec(tmp_path, runs=2, extra=extra.replace("k_x", "beta_outer"), name="w.toml")
    refused = subprocess.run([*CLI, "tune", str(wrong), "--out", str(tmp_path / "w")],
                             capture_output=True, text=True, timeout=60)  # fmt: skip
    assert refused.returncode == 2 and "beta_outer: not a gain of se3" in refused.stderr
    assert "k_Omega" in refused.stderr and not (tmp_path / "w").exists()
    out = tmp_path / "tune"
    done = subprocess.run([*CLI, "tune", str(spec), "--out", str(out), "--json"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout)
    rows = list(csv.DictReader((out / "trials" / "1" / "runs.csv").open()))
    assert [r["gains"] for r in rows] == [f"se3:{(out / 'trials' / '1.toml').resolve()}"] * 2
    best = load_law_gains_of("se3", str(out / "best_gains.toml"))
    assert best.k_x == pytest.approx(result["params"]["k_x"]) and 20.0 <= best.k_x <= 50.0
    assert best.k_R == 400.0  # the shipped set's, not searched
    flown = subprocess.run([*CLI, "simulate", "--controller", "se3", "--duration", "1", "--gains",
                            str(out / "best_gains.toml"), "--json"],
                           capture_output=True, text=True, timeout=120)  # fmt: skip
    assert flown.returncode == 0, flown.stderr


def test_a_campaign_compares_laws(tmp_path):
    """Gain sets naming other laws (`pid`, `se3:FILE`) fly them on the same drawn vehicles;
    a replay of a baseline's run is its row."""
    se3 = tmp_path / "se3.toml"
    se3.write_text((Path(__file__).parents[2] / "quadctl/data/gains_se3.toml").read_text())
    spec = write_spec(tmp_path, runs=2)
    laws = 'gains = ["tuned", "pid", "se3:se3.toml"]'
    spec.write_text(spec.read_text().replace('gains = ["tuned", "paper"]', laws))
    out = tmp_path / "out"
    done = campaign(str(spec), "--out", str(out), "--workers", "1")
    assert done.returncode == 0, done.stderr[-2000:]
    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert [r["gains"] for r in rows] == ["tuned"] * 2 + ["pid"] * 2 + ["se3:se3.toml"] * 2
    assert rows[0]["mass"] == rows[2]["mass"] == rows[4]["mass"]  # the same vehicles
    assert rows[0]["peak_error_m_x"] != rows[2]["peak_error_m_x"]  # different laws
    assert fly_run(str(spec), "se3:se3.toml", 1) == rows[5]


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).parents[2] / "campaigns").glob("*.toml")), ids=lambda p: p.name
)
def test_every_shipped_campaign_file_loads(path):
    """campaigns/: each spec loads with every gain set it names (and its [tune], if any);
    each gains file loads as its law's."""
    from quadctl.campaign.tune import tune_spec
    from quadctl.control.laws import load_law_gains_of

    text = path.read_text()
    if "[campaign]" not in text:
        law = "pid" if "velocity_p" in text else "se3" if "k_Omega" in text else "bsmc"
        load_law_gains_of(law, str(path), 3)
        return
    spec = load_spec(str(path))
    assert spec.runs == {"compare.toml": 10_000, "light_tail.toml": 400}.get(path.name, 1000)
    assert spec.scenario == 3
    if spec.tune:  # every law tuned by the same budget
        assert tune_spec(spec).trials == 64 and tune_spec(spec).runs == 500


def test_a_campaign_flies_vehicle_by_vehicle(tmp_path):
    """Every gain set flies run i before any flies run i + 1 (a campaign stopped early
    still compares its gain sets on the same vehicles); runs already in the table are
    not asked for again."""
    from quadctl.campaign.runner import Executor, run_campaign

    asked: list[tuple[str, int]] = []

    class Recording(Executor):
        def run(self, spec_path, work):
            asked.extend(work)
            return super().run(spec_path, work)

    spec = load_spec(str(write_spec(tmp_path, runs=2)))
    rows = run_campaign(spec, tmp_path / "out", Recording(workers=1))
    assert asked == [("tuned", 0), ("paper", 0), ("tuned", 1), ("paper", 1)]
    assert len(rows) == 4
    asked.clear()
    assert run_campaign(spec, tmp_path / "out", Recording(workers=1)) == rows
    assert asked == []
