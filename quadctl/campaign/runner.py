"""Running a campaign: runs flown in blocks (`fly_runs`, `quadctl.campaign.batch`; pure of
I/O but for their rows), a task of blocks at a time on a local process pool or a Ray
cluster, rows written to `runs.csv` as tasks finish; `fly_run` flies one run alone (a block
of one: the same row).

A row: `gains`, `run`, the drawn values, the metrics of `simulate --json` flattened per
axis (`peak_error_m_x` ...; not the wall time, which is no property of the run),
`diverged` and `passed`. Floats are written with `repr`, so a row read back is the row
written and a replay can be compared with it string for string. A campaign started again
on the same DIR skips the (gains, run) pairs already in its table (a line cut short by a
kill is dropped) and ends, like an uninterrupted one, with the table sorted by gain set
(in the spec's order) and run.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import sys
import time
import tomllib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from quadctl.campaign.batch import BLOCK, fly_block, run_setup
from quadctl.campaign.spec import DISPERSIONS, CampaignSpec, load_spec
from quadctl.metrics import METRIC_KEYS
from quadctl.params import load_vehicle

RUNS_FILE = "runs.csv"
SPEC_FILE = "campaign.json"  # the spec's fingerprint: a DIR holds one campaign's runs


class CampaignError(Exception):
    """A campaign that cannot run as asked (one line)."""


def metric_columns() -> list[str]:
    out = []
    for key in METRIC_KEYS:
        if key in ("rms_error_m", "peak_error_m"):
            out += [f"{key}_{a}" for a in "xyz"]
        else:
            out.append(key)
    return out


def drawn_columns(spec: CampaignSpec) -> list[str]:
    names = {d.name for d in spec.dispersions}
    cols = ["disturbance_seed", "sensor_seed"]
    for name, (_what, per_axis, _absolute) in DISPERSIONS.items():
        if name in names:
            cols += [f"{name}_{a}" for a in "xyz"] if per_axis else [name]
    return cols


def columns(spec: CampaignSpec) -> list[str]:
    return ["gains", "run", *drawn_columns(spec), *metric_columns(), "diverged", "passed"]


def _text(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


@lru_cache(maxsize=8)
def _spec(path: str) -> CampaignSpec:
    return load_spec(path)


@lru_cache(maxsize=2)
def _nominal(path: str | None):
    return load_vehicle(path)


def fly_run(spec_path: str, gains: str, index: int) -> dict[str, str]:
    """Run `index` of the spec under gain set `gains`: its row (strings, as in the CSV),
    flown as a block of one."""
    return fly_runs(spec_path, [(gains, index)])[0]


def fly_runs(spec_path: str, work: list[tuple[str, int]]) -> list[dict[str, str]]:
    """The rows of (gain set, run) pairs: the runs of each gain set flown together in
    blocks of at most BLOCK (`quadctl.campaign.batch`), in the order of `work`."""
    spec = _spec(spec_path)
    nominal = _nominal(None)
    rows: dict[tuple[str, int], dict[str, str]] = {}
    by_gains: dict[str, list[int]] = {}
    for gains, index in work:
        by_gains.setdefault(gains, []).append(index)
    for gains, indices in by_gains.items():
        dt = spec.law_of(gains, nominal).dt
        for k in range(0, len(indices), BLOCK):
            block = indices[k : k + BLOCK]
            drawn = [spec.draw(i, nominal) for i in block]
            setups = [run_setup(spec, nominal, d, dt) for d in drawn]
            flown = fly_block(spec, gains, nominal, setups)
            for i, d, (metrics, diverged) in zip(block, drawn, flown, strict=True):
                rows[(gains, i)] = _row(spec, gains, i, d, metrics, diverged)
    return [rows[pair] for pair in work]


def _row(spec: CampaignSpec, gains: str, index: int, drawn: dict, m: dict, diverged: bool):
    row: dict = {"gains": gains, "run": index}
    for key in drawn_columns(spec):
        row[key] = drawn[key]
    for key in METRIC_KEYS:
        if key in ("rms_error_m", "peak_error_m"):
            values = m[key] or (None, None, None)
            for a, v in zip("xyz", values, strict=True):
                row[f"{key}_{a}"] = v
        else:
            row[key] = m[key]
    row["diverged"] = diverged
    row["passed"] = passes(spec, m, diverged)
    return {k: _text(v) for k, v in row.items()}


def passes(spec: CampaignSpec, metrics: dict, diverged: bool) -> bool:
    """The spec's criteria: no divergence, every axis' peak error after 10 s within
    `peak_error_max` (a run too short to have any fails), settled in time if asked."""
    if diverged or metrics["peak_error_m"] is None:
        return False
    if max(metrics["peak_error_m"]) > spec.criteria.peak_error_max:
        return False
    limit = spec.criteria.settle_time_max
    settle = metrics["settle_time_s"]
    return limit is None or (settle is not None and settle <= limit)


def fingerprint(spec: CampaignSpec) -> str:
    """What makes two campaigns' runs the same: the spec's campaign, criteria and
    dispersion tables (not its [tune] table, nor comments) and the gain files' bytes."""
    with open(spec.path, "rb") as fh:
        table = tomllib.load(fh)
    table.pop("tune", None)
    h = hashlib.sha256(json.dumps(table, sort_keys=True).encode())
    for name in spec.gains:
        _law, resolved = spec.controller_of(name)
        if resolved is not None and resolved not in ("paper", "tuned"):
            h.update(Path(resolved).read_bytes())
    return h.hexdigest()


# --- the table -----------------------------------------------------------------------------


class RunTable:
    """`DIR/runs.csv`: the rows done so far (read at the start, a cut-off line dropped),
    and each new row appended and flushed as it comes."""

    def __init__(self, out: Path, spec: CampaignSpec):
        self.path = out / RUNS_FILE
        self.columns = columns(spec)
        self.rows: dict[tuple[str, int], dict[str, str]] = {}
        out.mkdir(parents=True, exist_ok=True)
        marker = out / SPEC_FILE
        mine = {"spec": spec.path, "fingerprint": fingerprint(spec)}
        if marker.is_file():
            theirs = json.loads(marker.read_text())
            if theirs.get("fingerprint") != mine["fingerprint"]:
                raise CampaignError(
                    f"{out} holds the runs of another campaign ({theirs.get('spec')}, or this "
                    "spec before it changed): give another --out, or delete it"
                )
        else:
            marker.write_text(json.dumps(mine) + "\n")
        if self.path.is_file():
            self._load()
        self._fh = open(self.path, "a", newline="")  # noqa: SIM115  closed by close()
        self._writer = csv.DictWriter(self._fh, self.columns, lineterminator="\n")
        if not self.rows and self._fh.tell() == 0:
            self._writer.writeheader()
            self._fh.flush()

    def _load(self) -> None:
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):  # killed mid-line: drop the partial row
            data = data[: data.rfind(b"\n") + 1]
            self.path.write_bytes(data)
        reader = csv.DictReader(io.StringIO(data.decode()))
        if data and reader.fieldnames != self.columns:
            raise CampaignError(f"{self.path}: its columns are not this spec's")
        for row in reader:
            self.rows[(row["gains"], int(row["run"]))] = row

    def add(self, row: dict[str, str]) -> None:
        self.rows[(row["gains"], int(row["run"]))] = row
        self._writer.writerow(row)
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()

    def finish(self, order: list[str]) -> list[dict[str, str]]:
        """The table sorted by gain set (in `order`) and run, written whole (atomically)."""
        self.close()
        rank = {g: i for i, g in enumerate(order)}
        rows = sorted(self.rows.values(), key=lambda r: (rank[r["gains"]], int(r["run"])))
        tmp = self.path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, self.columns, lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, self.path)
        return rows


# --- executors -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Executor:
    """Where the runs go: `workers` local processes (0: all cores), or Ray (`ray`: "local"
    starts an instance here with `workers` CPUs, "auto" joins the running cluster, or a
    cluster ADDRESS)."""

    workers: int = 0
    ray: str | None = None

    @property
    def cpus(self) -> int:
        return self.workers or os.cpu_count() or 1

    def run(self, spec_path: str, work: list[tuple[str, int]]) -> Iterator[list[dict[str, str]]]:
        size = task_size(work, self.cpus)
        chunks = [work[k : k + size] for k in range(0, len(work), size)]
        if not chunks:
            return iter(())
        if self.ray is not None:
            return _on_ray(self, spec_path, chunks)
        return _on_pool(self.cpus, spec_path, chunks)


def task_size(work: list[tuple[str, int]], cpus: int) -> int:
    """Runs per task: a block (BLOCK runs) of every gain set in the work, but no more than
    gives each CPU two tasks (a small campaign still uses them all)."""
    gain_sets = len({gains for gains, _ in work}) or 1
    return max(1, min(BLOCK * gain_sets, math.ceil(len(work) / (2 * cpus))))


def _on_pool(workers: int, spec_path: str, chunks) -> Iterator[list[dict[str, str]]]:
    import concurrent.futures as cf

    if workers == 1:  # no pool: the same function in this process
        for chunk in chunks:
            yield fly_runs(spec_path, chunk)
        return
    pool = _pool(workers)
    pending = [pool.submit(fly_runs, spec_path, chunk) for chunk in chunks]
    try:
        for done in cf.as_completed(pending):
            yield done.result()
    except cf.process.BrokenProcessPool:
        _pool.cache_clear()  # a worker died: the next campaign gets a new pool
        raise
    finally:
        for f in pending:
            f.cancel()


@lru_cache(maxsize=1)
def _pool(workers: int):
    """The process pool of this process's campaigns (a tune session's trials share it and
    its workers' loaded kernels), shut down at exit. Its workers are this process's own
    children (spawned, not forked from a server) and die with it, however it ends."""
    import atexit
    import concurrent.futures as cf
    import multiprocessing

    from quadctl.processes import die_with

    pool = cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=die_with, initargs=(os.getpid(),))  # fmt: skip
    atexit.register(pool.shutdown, cancel_futures=True)
    return pool


def _on_ray(executor: Executor, spec_path: str, chunks) -> Iterator[list[dict[str, str]]]:
    try:
        import ray
    except ImportError:
        raise CampaignError(
            "--ray needs Ray: pip install -e '.[cluster]' (or pip install 'ray[default]')"
        ) from None
    if not ray.is_initialized():  # kept for this process's later campaigns (tune trials)
        if executor.ray == "local":
            ray.init(num_cpus=executor.cpus, include_dashboard=False, log_to_driver=False)
        else:
            try:
                ray.init(address=executor.ray, log_to_driver=False)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise CampaignError(
                    f"--ray {executor.ray}: cannot join the cluster: {exc}"
                ) from None
    task = ray.remote(fly_runs)
    pending = [task.remote(spec_path, chunk) for chunk in chunks]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref)


# --- a campaign ----------------------------------------------------------------------------


def progress_line(done: int, total: int, skipped: int, started: float, steps: int = 0) -> str:
    """runs done/total, the rate of this session (runs/s and, given the `steps` of a run,
    vehicle-steps/s) and the time left at it."""
    elapsed = time.perf_counter() - started
    fresh = done - skipped
    rate = fresh / elapsed if elapsed > 0 else 0.0
    left = (total - done) / rate if rate > 0 else math.inf
    eta = "?" if math.isinf(left) else f"{left:.0f} s"
    speed = f"{rate:.1f} runs/s"
    if steps:
        speed += f", {rate * steps / 1e6:.2f} M vehicle-steps/s"
    return f"campaign: {done}/{total} runs ({speed}, ETA {eta})"


def run_campaign(
    spec: CampaignSpec,
    out: Path,
    executor: Executor,
    say: Callable[[str], None] | None = None,
    gains: Iterable[str] | None = None,
    runs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, str]]:
    """Fly every (gain set, run) of the spec not yet in DIR's table; the whole table, sorted.
    `gains` and `runs` narrow it (a tune trial: its own gain set, its first runs). Progress:
    `progress(done, total)` after every chunk if given, else a `say` line a second."""
    order = list(gains if gains is not None else spec.gains)
    count = spec.runs if runs is None else runs
    table = RunTable(out, spec)
    try:
        # vehicle by vehicle: every gain set flies run i before any flies run i + 1, so a
        # campaign stopped early still compares its gain sets on the same vehicles
        work = [(g, i) for i in range(count) for g in order if (g, i) not in table.rows]
        total = len(order) * count
        skipped = total - len(work)
        if say is not None and skipped:
            say(f"campaign: {skipped} of {total} runs already in {table.path}: skipped")
        if say is not None and work:
            say(f"campaign: {len(work)} runs in tasks of {task_size(work, executor.cpus)}, "
                f"flown in blocks of up to {BLOCK} runs a compiled call, on {executor.cpus} "
                f"{'Ray CPUs' if executor.ray else 'local workers'}")  # fmt: skip
        started = time.perf_counter()
        steps = round(spec.duration / spec.law_of(order[0], _nominal(None)).dt) if order else 0
        last = 0.0
        done = skipped
        for rows in executor.run(spec.path, work):
            for row in rows:
                table.add(row)
            done += len(rows)
            now = time.perf_counter()
            if progress is not None:
                progress(done, total)
            elif say is not None and (now - last > 1.0 or done == total):
                last = now
                say(progress_line(done, total, skipped, started, steps))
    finally:
        table.close()
    keep = {(g, i) for g in order for i in range(count)}
    rows = table.finish(list(spec.gains) + [g for g in order if g not in spec.gains])
    return [r for r in rows if (r["gains"], int(r["run"])) in keep]


def stderr_say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
