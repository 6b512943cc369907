"""The report of a flight that is not the paper's (issue 26): hovering, flown by hand,
missions, offboard, fleets. The tracking error against the reference actually flown, for
the whole flight and per command; each command's latency; when the vehicle reached each
point a command flew it to. The paper's own flights keep the paper's table
(`quadctl.metrics`): its settle time and overshoot are of its initial offset, which other
flights do not have. Pure: arrays and the controller's command log in, dicts out.
"""

from __future__ import annotations

import math

import numpy as np

PAPER_TRAJECTORY = "helix"
REACH_FLOOR_M = 0.05  # a point is reached within its acceptance radius, and at least this
COMMON_KEYS = (  # the metrics of `quadctl.metrics` that every flight has
    "peak_motor_speed",
    "motor_saturation_s",
    "torque_effort_Nms",
    "wall_time_s",
    "realtime_factor",
)
_HALF_US = 5e-7  # step times are whole µs: compared with this slack


def is_papers(trajectory: str, commands: list[dict]) -> bool:
    """The paper's flight: its helix from the start, and no command flown."""
    return trajectory == PAPER_TRAJECTORY and all(c["route"] == "start" for c in commands)


def _finite(value) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def error_stats(norms: np.ndarray) -> dict | None:
    """RMS, 95th percentile and peak of the error norms (m), each None if not finite (a
    diverged flight); None for no rows."""
    if not len(norms):
        return None
    values = (np.sqrt(np.mean(norms * norms)), np.percentile(norms, 95), np.max(norms))
    return dict(zip(("rms_m", "p95_m", "peak_m"), map(_finite, values), strict=True))


def flight_report(rec: dict[str, np.ndarray] | None, commands: list[dict]) -> dict:
    """The tracking error ‖p^d − p‖ of the whole flight (`tracking_error_m`) and a
    segment per command flown (`segments`), from a record's t, position, position_d
    (without a record: the commands alone, no error, no point reached)."""
    if rec is None:
        rec = {"t": np.zeros(0), "position": np.zeros((0, 3)), "position_d": np.zeros((0, 3))}
    norms = np.linalg.norm(rec["position_d"] - rec["position"], axis=1)
    return {
        "tracking_error_m": error_stats(norms),
        "segments": segments(rec["t"], rec["position"], norms, commands),
    }


def segments(t: np.ndarray, position: np.ndarray, norms: np.ndarray, commands: list[dict]):
    """A segment per command of the log (`ReferenceManager.flown`), from its first step to
    the next one's (the last: to the flight's end): what it was, when it arrived and began,
    its latency, its tracking error (no key for no rows), the points it flew to."""
    out = []
    for k, c in enumerate(commands):
        last = k + 1 == len(commands)
        t_end = (float(t[-1]) if len(t) else c["t_start"]) if last else commands[k + 1]["t_start"]
        i0 = int(np.searchsorted(t, c["t_start"] - _HALF_US))
        i1 = len(t) if last else int(np.searchsorted(t, t_end - _HALF_US))
        seg = {"command": c["kind"], "route": c["route"], "mode": c["mode"],
               "t_start_s": c["t_start"], "t_end_s": max(t_end, c["t_start"])}  # fmt: skip
        if "t_received" in c:
            seg["t_received_s"] = c["t_received"]
        if "latency_s" in c:
            seg["latency_s"] = c["latency_s"]
        stats = error_stats(norms[i0:i1])
        if stats is not None:
            seg["tracking_error_m"] = stats
        since = seg.get("t_received_s", c["t_start"])
        seg["waypoints"] = reached(t[i0:i1], position[i0:i1], c.get("targets", []), since)
        out.append(seg)
    return out


def reached(t: np.ndarray, position: np.ndarray, targets: list[dict], since: float):
    """Each point flown to (`plan_targets`): the reference's time there, the vehicle's
    closest approach and, if it came within the point's radius (at least REACH_FLOOR_M),
    when first and how long after `since`; in order: a point is looked for from where the
    one before it was reached. No points for no rows."""
    if not len(t):
        return []
    out, start = [], 0
    for w in targets:
        dist = np.linalg.norm(position - np.asarray(w["position"]), axis=1)
        radius = max(w["radius"], REACH_FLOOR_M)
        row = {"position": w["position"], "radius_m": radius, "t_reference_s": w["t"],
               "closest_m": _finite(dist.min())}  # fmt: skip
        hits = np.flatnonzero(dist[start:] <= radius)
        if len(hits):
            start += int(hits[0])
            row["t_reached_s"] = float(t[start])
            row["time_to_s"] = float(t[start]) - since
        out.append(row)
    return out


def fitting_report(metrics: dict, commands: list[dict], trajectory: str, rec) -> dict:
    """The report that fits the flight: the paper's metrics (`report: paper`) for the
    paper's flight, else the flight report (`report: flight`) with the metrics every flight
    has; `rec()` loads the record (t, position, position_d) only when it is needed."""
    if is_papers(trajectory, commands):
        return {"report": "paper", **metrics}
    common = {k: metrics.get(k) for k in COMMON_KEYS}
    if "failsafes" in metrics:
        common["failsafes"] = metrics["failsafes"]
    return {"report": "flight", **flight_report(rec(), commands), **common}
