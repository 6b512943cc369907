"""A campaign's summary and plots, from its table alone.

Per gain set: runs, passed, the success rate with its Wilson 95 % interval, divergences,
p50/p95/p99/max of every metric column, and the worst runs (largest peak error) with the
command that replays each alone.
"""

from __future__ import annotations

import math
import shlex
from pathlib import Path

import numpy as np

from quadctl.campaign.runner import drawn_columns, metric_columns
from quadctl.campaign.spec import CampaignSpec

PERCENTILES = (50, 95, 99)
WORST = 5
Z95 = 1.959963984540054


def wilson(passed: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a success rate passed/n."""
    if n == 0:
        return (0.0, 1.0)
    p = passed / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def _value(text: str) -> float:
    return float(text) if text else math.nan


def peak(row: dict[str, str]) -> float:
    """The run's worst axis peak error after 10 s (inf when it has none: diverged)."""
    values = [_value(row[f"peak_error_m_{a}"]) for a in "xyz"]
    return math.inf if any(math.isnan(v) for v in values) else max(values)


def replay_command(spec: CampaignSpec, gains: str, run: int) -> str:
    return (
        f"quadctl simulate --campaign {shlex.quote(spec.path)} --run {run} "
        f"--gains {shlex.quote(gains)} --json"
    )


def summarise(spec: CampaignSpec, rows: list[dict[str, str]]) -> dict:
    out: dict = {"spec": spec.path, "runs_per_gain_set": spec.runs, "gain_sets": {}}
    for gains in dict.fromkeys(r["gains"] for r in rows):
        mine = [r for r in rows if r["gains"] == gains]
        n = len(mine)
        passed = sum(r["passed"] == "true" for r in mine)
        low, high = wilson(passed, n)
        stats = {}
        for col in [*metric_columns(), "peak_error_m"]:
            values = np.array(
                [peak(r) for r in mine] if col == "peak_error_m" else [_value(r[col]) for r in mine]
            )
            values = values[np.isfinite(values)]
            if len(values) == 0:
                stats[col] = None
                continue
            ps = np.percentile(values, PERCENTILES)
            stats[col] = {
                **{f"p{q}": float(v) for q, v in zip(PERCENTILES, ps, strict=True)},
                "max": float(values.max()),
            }
        worst = sorted(mine, key=peak, reverse=True)[:WORST]
        out["gain_sets"][gains] = {
            "runs": n,
            "passed": passed,
            "success_rate": passed / n if n else None,
            "success_ci95": [low, high],
            "diverged": sum(r["diverged"] == "true" for r in mine),
            "metrics": stats,
            "worst": [_worst(spec, gains, r) for r in worst],
        }
    return out


def _worst(spec: CampaignSpec, gains: str, row: dict[str, str]) -> dict:
    value = peak(row)
    return {
        "run": int(row["run"]),
        "peak_error_m": value if math.isfinite(value) else None,
        "diverged": row["diverged"] == "true",
        "replay": replay_command(spec, gains, int(row["run"])),
    }


def format_summary(summary: dict) -> str:
    lines = []
    for gains, s in summary["gain_sets"].items():
        low, high = s["success_ci95"]
        pk = s["metrics"]["peak_error_m"]
        lines.append(
            f"{gains}: {s['passed']}/{s['runs']} passed ({100 * s['success_rate']:.1f} %, "
            f"95 % CI {100 * low:.1f}–{100 * high:.1f} %), {s['diverged']} diverged"
        )
        if pk is not None:
            lines.append(
                "  peak error after 10 s (worst axis): "
                f"p50 {pk['p50'] * 1e3:.2f} mm, p95 {pk['p95'] * 1e3:.2f} mm, "
                f"p99 {pk['p99'] * 1e3:.2f} mm, max {pk['max'] * 1e3:.2f} mm"
            )
        w = s["worst"][0] if s["worst"] else None
        if w is not None:
            lines.append(f"  worst: run {w['run']}: {w['replay']}")
    return "\n".join(lines)


def draw_campaign(spec: CampaignSpec, rows: list[dict[str, str]], out: Path) -> list[Path]:
    """peak_error.png (a box per gain set), peak_error_cdf.png, and
    peak_error_vs_parameters.png (the peak error against each drawn value)."""
    from quadctl.offline.report import figure, save_figure

    sets = list(dict.fromkeys(r["gains"] for r in rows))
    peaks = {g: np.array([peak(r) for r in rows if r["gains"] == g]) for g in sets}
    shown = {g: np.where(np.isfinite(v), v, np.nan) * 1e3 for g, v in peaks.items()}
    paths = []
    fig = figure(figsize=(6, 4))
    ax = fig.subplots()
    ax.boxplot([v[np.isfinite(v)] for v in shown.values()], tick_labels=sets)
    ax.set_ylabel("peak error after 10 s, worst axis (mm)")
    ax.set_title(f"{len(rows)} runs ({', '.join(sets)})")
    paths.append(save_figure(fig, out / "peak_error.png"))
    fig = figure(figsize=(6, 4))
    ax = fig.subplots()
    for g, v in shown.items():
        finite = np.sort(v[np.isfinite(v)])
        ax.step(finite, np.arange(1, len(finite) + 1) / len(v), where="post", label=g)
    ax.axvline(spec.criteria.peak_error_max * 1e3, color="k", ls="--", lw=0.8, label="criterion")
    ax.set_xscale("log")
    ax.set_xlabel("peak error after 10 s, worst axis (mm)")
    ax.set_ylabel("fraction of runs")
    ax.legend()
    paths.append(save_figure(fig, out / "peak_error_cdf.png"))
    params = [c for c in drawn_columns(spec) if not c.endswith("_seed")]
    if params:
        cols = min(3, len(params))
        rows_n = math.ceil(len(params) / cols)
        fig = figure(figsize=(4 * cols, 3 * rows_n))
        axes = fig.subplots(rows_n, cols, squeeze=False)
        for ax, name in zip(axes.flat, params, strict=False):
            for g in sets:
                mine = [r for r in rows if r["gains"] == g]
                ax.scatter([float(r[name]) for r in mine], [peak(r) * 1e3 for r in mine], s=4,
                           label=g)  # fmt: skip
            ax.set_yscale("log")
            ax.set_xlabel(name)
            ax.set_ylabel("peak error (mm)")
        for ax in list(axes.flat)[len(params) :]:
            ax.axis("off")
        axes.flat[0].legend()
        paths.append(save_figure(fig, out / "peak_error_vs_parameters.png"))
    return paths
