"""`quadctl up --json` (issue 24), from real lockstep runs: one vehicle and a fleet of two,
each report judged by its published JSON Schema (docs/schemas/up_report.json,
up_fleet_report.json) — no key it does not name, every number a number — with each
vehicle's controller summary beside its metrics."""

from __future__ import annotations

import json
import subprocess

from sitl_harness import CLI, report_violations

STEPS = 1000  # 2 s at 500 Hz


def up_json(out, *extra: str) -> dict:
    done = subprocess.run(
        [*CLI, "up", "--duration", "2", "--gcs", "none", "--json", "--out", str(out), *extra],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def keys_with_text(value, key: str | None = None) -> set[str]:
    """The keys, at any depth, whose values are strings."""
    if isinstance(value, dict):
        return set().union(*(keys_with_text(v, k) for k, v in value.items()))
    if isinstance(value, list):
        return set().union(*(keys_with_text(v, key) for v in value))
    return {key} if isinstance(value, str) else set()


def test_the_single_vehicle_json_is_typed_and_as_published(tmp_path):
    """The metrics at the top (as before), the plant's and the controller's summaries
    beside them, typed: only the estimator's source is a word."""
    report = up_json(tmp_path / "run")
    assert report_violations(report, "up_report") == []
    assert keys_with_text(report) == {"estimator"}
    assert report["settle_time_s"] < 1.0
    plant, controller = report["plant"], report["controller"]
    assert plant["steps"] == controller["steps"] == STEPS and plant["sim_s"] == 2.0
    assert plant["commands"] >= STEPS and plant["latency_p50_us"] > 0
    assert controller["states"] >= STEPS and controller["lost"] == 0


def test_the_fleet_json_is_typed_and_as_published(tmp_path):
    """Two vehicles: each one's metrics, its controller's summary (the periods it
    commanded, its failsafes, its link) and the plant's summary of its link; the plant's
    clock at the top."""
    report = up_json(tmp_path / "fleet", "--vehicles", "2")
    assert report_violations(report, "up_fleet_report") == []
    assert keys_with_text(report) == {"name", "estimator"}
    assert report["plant"]["steps"] == STEPS and report["plant"]["vehicles"] == 2
    for name, vehicle in zip(("uav1", "uav2"), report["vehicles"], strict=True):
        assert vehicle["name"] == name and vehicle["settle_time_s"] < 1.0
        assert vehicle["controller"]["steps"] == STEPS and vehicle["controller"]["lost"] == 0
        assert vehicle["plant"]["commands"] >= STEPS
