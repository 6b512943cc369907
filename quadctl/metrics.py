"""The metrics of SPEC §3, computed from a flight record, whole or block by block, or
row by row inside a compiled loop (`metrics_row`, the one source of them)."""

from __future__ import annotations

import math

import numpy as np
from numba import float64, njit, void

STEADY_STATE_FROM_S = 10.0
SETTLE_FRACTION = 0.1
NO_OFFSET_M = 1e-3  # an initial z error smaller than this has no overshoot to speak of

METRIC_KEYS = (
    "settle_time_s",
    "overshoot_z",
    "rms_error_m",
    "peak_error_m",
    "peak_motor_speed",
    "motor_saturation_s",
    "torque_effort_Nms",
)

# The accumulator of the metrics, float64[M_SIZE]: rows seen; the settle threshold (10 % of
# the first error norm) and the first z error; the settle time so far and whether the last
# row was outside the threshold (its time then unknown); whether z has reached z^d, the
# overshoot; Σ e² and max |e| per axis over t ≥ 10 s and the count of those rows; the
# fastest motor command and the rows with a motor at a limit; Σ ‖τ‖ over the rows.
M_ROWS = 0
M_THRESHOLD = 1
M_EZ0 = 2
M_SETTLE = 3
M_OUTSIDE = 4
M_CROSSED = 5
M_OVERSHOOT = 6
M_SQ = 7
M_PEAK = 10
M_STEADY = 13
M_OMEGA_MAX = 14
M_SATURATED = 15
M_TORQUE = 16
M_SIZE = 17


@njit(cache=True)
def _max(a, b):
    """np.maximum of two floats: NaN if either is."""
    if a != a or b > a:
        return a if a != a else b
    return a if b == b else b


@njit(void(float64[::1]), cache=True)
def metrics_start(M):
    """An empty accumulator, in place."""
    M[:] = 0.0
    M[M_OMEGA_MAX] = -np.inf


@njit(cache=True)
def metrics_row(M, t, p, p_d, omega, saturated, torque):
    """One row of the flight into the accumulator M (in place): time t, position p, its
    reference p^d (3 floats each), the motor command ω (4), whether a motor was at a
    limit and the torque τ (3). The error e = p^d − p; its norm against the settle
    threshold (the settle time: the time of the row after the last one outside);
    e_z / e_z(0) ≤ 0 once z has passed z^d (the overshoot: its largest excursion from that
    row until t = 10 s); e² and |e| per axis from t = 10 s on; ‖τ‖."""
    ex, ey, ez = p_d[0] - p[0], p_d[1] - p[1], p_d[2] - p[2]
    norm = math.sqrt(ex * ex + ey * ey + ez * ez)
    if M[M_ROWS] == 0.0:
        M[M_THRESHOLD], M[M_EZ0] = SETTLE_FRACTION * norm, ez
    if norm >= M[M_THRESHOLD]:
        M[M_OUTSIDE] = 1.0
    elif M[M_OUTSIDE] != 0.0:
        M[M_SETTLE], M[M_OUTSIDE] = t, 0.0
    unsteady = t < STEADY_STATE_FROM_S - 1e-9
    if M[M_EZ0] != 0.0:
        signed = ez / M[M_EZ0]  # 1 at start, ≤ 0 once z has passed z^d
        if M[M_CROSSED] == 0.0 and signed <= 0.0:
            M[M_CROSSED] = 1.0
            M[M_OVERSHOOT] = -signed if -signed > M[M_OVERSHOOT] else M[M_OVERSHOOT]
        elif M[M_CROSSED] != 0.0 and unsteady and -signed > M[M_OVERSHOOT]:
            M[M_OVERSHOOT] = -signed
    if not unsteady:
        e = (ex, ey, ez)
        for i in range(3):
            M[M_SQ + i] += e[i] * e[i]
            M[M_PEAK + i] = _max(M[M_PEAK + i], abs(e[i]))
        M[M_STEADY] += 1.0
    for i in range(4):
        M[M_OMEGA_MAX] = _max(M[M_OMEGA_MAX], omega[i])
    if saturated:
        M[M_SATURATED] += 1.0
    M[M_TORQUE] += math.sqrt(torque[0] * torque[0] + torque[1] * torque[1] + torque[2] * torque[2])
    M[M_ROWS] += 1.0


_COLUMN = float64[::1]
_COLUMNS = float64[:, ::1]


@njit(void(_COLUMN, _COLUMN, _COLUMNS, _COLUMNS, _COLUMNS, _COLUMN, _COLUMNS), cache=True)
def _metrics_rows(M, t, position, position_d, omega, saturated, torque):
    for k in range(t.shape[0]):
        metrics_row(M, t[k], position[k], position_d[k], omega[k], saturated[k], torque[k])


def metrics_of(M: np.ndarray, dt: float) -> dict:
    """The metrics (`flight_metrics`' dict) of an accumulator."""
    rows, steady = int(M[M_ROWS]), int(M[M_STEADY])
    if steady:
        rms = np.sqrt(M[M_SQ : M_SQ + 3] / steady).tolist()
        peak = M[M_PEAK : M_PEAK + 3].tolist()
    else:
        rms = peak = None
    return {
        "settle_time_s": float(M[M_SETTLE]) if rows and not M[M_OUTSIDE] else None,
        "overshoot_z": float(M[M_OVERSHOOT]) if abs(M[M_EZ0]) >= NO_OFFSET_M else None,
        "rms_error_m": rms,
        "peak_error_m": peak,
        "peak_motor_speed": float(M[M_OMEGA_MAX]) if rows else None,
        "motor_saturation_s": float(int(M[M_SATURATED]) * dt),
        "torque_effort_Nms": float(M[M_TORQUE] * dt),
    }


def flight_metrics(rec: dict[str, np.ndarray], dt: float) -> dict:
    """Settle time, z overshoot, RMS/peak error per axis after 10 s, motor use.

    - settle_time_s: first time after which ‖p^d − p‖ stays below 10 % of its initial
      value (√2 m on the paper's path); None if it never settles.
    - overshoot_z: largest excursion of z past z^d after z first reaches z^d and
      before t = 10 s, as a fraction of the initial z error (0.05 = 5 %); 0 if it never
      crosses; None with no initial z error (under NO_OFFSET_M).
    - rms_error_m, peak_error_m: per axis [x, y, z] over t ≥ 10 s (None if shorter).
    - peak_motor_speed: rad/s; motor_saturation_s: time with any motor at a limit.
    - torque_effort_Nms: ∫‖τ‖ dt over the flight, N m s (what the control costs).

    Row by row (`metrics_row`): the record may come in blocks (`MetricsStream`) or not at
    all (a compiled loop accumulates as it flies); the result is the same. A non-finite
    row (a diverged flight's last) makes the RMS, peak and peak motor speed NaN.
    """
    stream = MetricsStream(dt)
    stream.add(rec)
    return stream.result()


def _column(values) -> np.ndarray:
    """A record column as the typed kernel takes it: float64, C-contiguous, writable (a copy
    only where it is not)."""
    return np.require(values, np.float64, ("C", "W"))


class MetricsStream:
    """`flight_metrics` of a record that arrives block by block (a daemon's, as it flies):
    `add(block)` per block of rows in time order, `result()` at any moment — the metrics of
    the flight so far at the cost of the last block, however long the flight."""

    def __init__(self, dt: float | None = None) -> None:
        self.dt = dt  # the control period (s): needed by the result
        self._M = np.empty(M_SIZE)
        metrics_start(self._M)

    @property
    def rows(self) -> int:
        return int(self._M[M_ROWS])

    def add(self, rec: dict[str, np.ndarray]) -> None:
        if len(rec["t"]):
            cols = [_column(rec[k]) for k in ("t", "position", "position_d", "omega",
                                              "saturated", "torque")]  # fmt: skip
            _metrics_rows(self._M, *cols)

    def result(self) -> dict:
        return metrics_of(self._M, self.dt)


def _fmt(value, unit: str = "", digits: int = 3) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, list):
        return "[" + ", ".join(f"{v:.{digits}f}" for v in value) + "]" + unit
    return f"{value:.{digits}f}{unit}"


def _percent(fraction: float | None) -> str:
    return "n/a (no initial z offset)" if fraction is None else _fmt(100.0 * fraction, " %", 1)


def format_metrics(m: dict, header: str) -> str:
    """The table printed at the end of every run: the paper's metrics, or the flight
    report (`report: flight`, `quadctl.flight_report`) for a flight that is not the paper's."""
    if m.get("report") == "flight":
        return format_flight(m, header)
    settle = m.get("settle_time_s")
    rows = [
        (
            "settle time (‖p^e‖ < 10 % of initial)",
            "never" if settle is None else _fmt(settle, " s"),
        ),
        ("overshoot in z", _percent(m["overshoot_z"])),
        ("RMS error after 10 s [x, y, z]", _fmt(m.get("rms_error_m"), " m", 4)),
        ("peak error after 10 s [x, y, z]", _fmt(m.get("peak_error_m"), " m", 4)),
    ]
    return _table(header, rows + _common_rows(m))


def _common_rows(m: dict) -> list[tuple[str, str]]:
    """The rows every flight has: the motors, the effort, the clock."""
    rows = [
        ("peak motor speed", _fmt(m["peak_motor_speed"], " rad/s", 0)),
        ("time at a motor limit", _fmt(m["motor_saturation_s"], " s")),
        ("torque effort ∫‖τ‖ dt", _fmt(m.get("torque_effort_Nms"), " N m s")),
    ]
    if "failsafes" in m:
        rows.append(("failsafes (no state for 0.1 s)", _failsafes(m["failsafes"])))
    if m.get("wall_time_s") is not None:
        rows.append(("wall time", _fmt(m["wall_time_s"], " s", 2)))
    if m.get("realtime_factor") is not None:
        rows.append(("real-time factor", _fmt(m["realtime_factor"], "x", 1)))
    return rows


def _failsafes(failsafes: list[dict]) -> str:
    """`none`, or each failsafe: when it began (flight time) and how long it lasted."""
    if not failsafes:
        return "none"
    shown = [f"at {f['t_s']:.3f} s for "
             + ("the rest of the flight" if f["duration_s"] is None else f"{f['duration_s']:.2f} s")
             for f in failsafes[:5]]  # fmt: skip
    more = f", … {len(failsafes) - 5} more (all in --json)" if len(failsafes) > 5 else ""
    return f"{len(failsafes)}: " + ", ".join(shown) + more


def _table(header: str, rows: list[tuple[str, str]]) -> str:
    width = max(len(name) for name, _ in rows)
    lines = [header, "-" * max(len(header), width + 20)]
    lines += [f"{name:<{width}}  {value}" for name, value in rows]
    return "\n".join(lines)


def _stats(e: dict | None) -> str:
    """RMS, p95 and peak of an error (`flight_report.error_stats`)."""
    if e is None:
        return "n/a"
    return ", ".join(f"{k} {_fmt(e[f'{k.lower()}_m'], ' m', 4)}" for k in ("RMS", "p95", "peak"))


SEGMENTS_SHOWN = 20  # a flight of more commands shows its first and last half of these


def format_flight(m: dict, header: str) -> str:
    """The flight report: the tracking error of the whole flight and the rows every flight
    has, then a row per command flown, the points it flew to under it."""
    rows = [("tracking error ‖p^d − p‖, whole flight", _stats(m["tracking_error_m"]))]
    rows += _common_rows(m)
    segs = m["segments"]
    half = SEGMENTS_SHOWN // 2
    shown = segs if len(segs) <= SEGMENTS_SHOWN else [*segs[:half], None, *segs[-half:]]
    table = [("command", "route", "from s", "arrived s", "latency ms", "RMS m", "p95 m",
              "peak m")]  # fmt: skip
    points: dict[int, list[str]] = {}
    for seg in shown:
        if seg is None:
            points[len(table) - 1] = [f"… {len(segs) - 2 * half} more commands (all in --json)"]
            continue
        table.append(_segment_row(seg))
        points[len(table) - 1] = [_point_line(w, "t_received_s" in seg) for w in seg["waypoints"]]
    return _table(header, rows) + "\n\n" + _columns(table, points, right_from=2)


def _segment_row(seg: dict) -> tuple[str, ...]:
    e = seg.get("tracking_error_m") or {}
    received, latency = seg.get("t_received_s"), seg.get("latency_s")
    return (
        seg["command"], seg["route"], f"{seg['t_start_s']:.3f}",
        "—" if received is None else f"{received:.3f}",
        "—" if latency is None else f"{latency * 1e3:.1f}",
        *(_fmt(e.get(k), "", 4) for k in ("rms_m", "p95_m", "peak_m")),
    )  # fmt: skip


def _point_line(w: dict, arrived: bool) -> str:
    """A point flown to, under its command's row: when it was reached, or how close."""
    where = "[" + ", ".join(f"{c:.2f}" for c in w["position"]) + "]"
    within = f"within {w['radius_m']:.2f} m; closest {_fmt(w['closest_m'], ' m')}"
    if "t_reached_s" not in w:
        return f"  → {where}: not reached ({within})"
    since = "after it arrived" if arrived else "after the start"
    when = f"reached at {w['t_reached_s']:.3f} s, {w['time_to_s']:.3f} s {since}"
    return f"  → {where}: {when} ({within})"


def _columns(rows: list[tuple[str, ...]], below: dict[int, list[str]] | None = None,
             right_from: int | None = None) -> str:  # fmt: skip
    """Rows as aligned columns, the first row their names; lines `below[i]` under row i;
    the cells from column `right_from` on (numbers) right-aligned."""
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    right = len(widths) if right_from is None else right_from
    lines = []
    for i, r in enumerate(rows):
        cells = [c.ljust(w) if k < right or i == 0 else c.rjust(w)
                 for k, (c, w) in enumerate(zip(r, widths, strict=True))]  # fmt: skip
        lines.append("  ".join(cells).rstrip())
        lines += (below or {}).get(i, [])
    return "\n".join(lines)


def format_fleet(report: dict, header: str) -> str:
    """A fleet's tables: a row per vehicle, the paper's flights (worst axis of the errors)
    apart from the others (`report: flight`), then the plant's clock."""
    paper = [("vehicle", "settle s", "RMS m (worst)", "peak m (worst)", "at limit s")]
    flight = [("vehicle", "commands", "RMS m", "p95 m", "peak m", "latency ms (max)",
               "at limit s")]  # fmt: skip
    for v in report["vehicles"]:
        if "error" in v:
            paper.append((v["name"], v["error"], "", "", ""))
        elif v.get("report") == "flight":
            flight.append(_fleet_flight_row(v))
        else:
            paper.append(_fleet_paper_row(v))
    tables = [_columns(paper)] if len(paper) > 1 else []
    tables += [_columns(flight, right_from=1)] if len(flight) > 1 else []
    width = max(len(line) for t in tables for line in t.splitlines())
    lines = [header, "-" * max(len(header), width), "\n\n".join(tables)]
    plant = report.get("plant", {})
    keys = ("steps", "sim_s", "wall_s", "missed_deadlines", "jitter_p99_us")
    if plant:
        lines.append("plant: " + ", ".join(f"{k} {plant[k]}" for k in keys if k in plant))
    return "\n".join(lines)


def _fleet_paper_row(v: dict) -> tuple[str, ...]:
    settle = v.get("settle_time_s")
    rms, peak = v.get("rms_error_m"), v.get("peak_error_m")
    return (
        v["name"],
        "never" if settle is None else f"{settle:.3f}",
        "n/a" if rms is None else f"{max(rms):.4f}",
        "n/a" if peak is None else f"{max(peak):.4f}",
        f"{v['motor_saturation_s']:.3f}",
    )


def _fleet_flight_row(v: dict) -> tuple[str, ...]:
    e = v["tracking_error_m"] or {}
    latencies = [s["latency_s"] for s in v["segments"] if "latency_s" in s]
    return (
        v["name"],
        str(len(latencies)),
        *(_fmt(e.get(k), "", 4) for k in ("rms_m", "p95_m", "peak_m")),
        f"{max(latencies) * 1e3:.1f}" if latencies else "—",
        f"{v['motor_saturation_s']:.3f}",
    )


CHATTER_CUTOFF_HZ = 5.0  # the torque above this is chattering


def effort_metrics(rec: dict[str, np.ndarray], dt: float) -> dict:
    """What the control costs, for comparing laws (not part of SPEC §3's set but the
    first): ∫‖τ‖ dt (N m s, `flight_metrics`' own), ∫u_th dt (N s), and the chattering —
    the RMS over t ≥ 10 s (the take-off left out) of the torque's part above
    `CHATTER_CUTOFF_HZ` (N m, the torque minus its first-order low-pass)."""
    torque, thrust = rec["torque"], rec["thrust"]
    k = min(1.0, 2.0 * np.pi * CHATTER_CUTOFF_HZ * dt)
    low = np.empty_like(torque)
    acc = torque[0].copy()
    for i, row in enumerate(torque):
        acc += k * (row - acc)
        low[i] = acc
    high = (torque - low)[rec["t"] >= STEADY_STATE_FROM_S - 1e-9]
    return {
        "torque_effort_Nms": flight_metrics(rec, dt)["torque_effort_Nms"],
        "thrust_effort_Ns": float(np.sum(thrust) * dt),
        "chattering_Nm": float(np.sqrt(np.mean(np.sum(high * high, axis=1))))
        if len(high)
        else None,
    }
