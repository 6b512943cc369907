"""The metrics of SPEC §3, computed from a flight record, whole or block by block."""

from __future__ import annotations

import numpy as np

STEADY_STATE_FROM_S = 10.0
SETTLE_FRACTION = 0.1

METRIC_KEYS = (
    "settle_time_s",
    "overshoot_z",
    "rms_error_m",
    "peak_error_m",
    "peak_motor_speed",
    "motor_saturation_s",
)


def flight_metrics(rec: dict[str, np.ndarray], dt: float) -> dict:
    """Settle time, z overshoot, RMS/peak error per axis after 10 s, motor use.

    - settle_time_s: first time after which ‖p^d − p‖ stays below 10 % of its initial
      value (√2 m on the paper's path); None if it never settles.
    - overshoot_z: largest excursion of z past z^d after z first reaches z^d and
      before t = 10 s, as a fraction of the initial z error (0.05 = 5 %); 0 if it never crosses.
    - rms_error_m, peak_error_m: per axis [x, y, z] over t ≥ 10 s (None if shorter).
    - peak_motor_speed: rad/s; motor_saturation_s: time with any motor at a limit.

    The record may come in blocks (`MetricsStream`): this is one block, the whole flight.
    """
    stream = MetricsStream(dt)
    stream.add(rec)
    return stream.result()


class MetricsStream:
    """`flight_metrics` of a record that arrives block by block (a daemon's, as it flies):
    `add(block)` per block of rows in time order, `result()` at any moment — the metrics of
    the flight so far at the cost of the last block, however long the flight."""

    def __init__(self, dt: float | None = None) -> None:
        self.dt = dt  # the control period (s): needed by the result
        self.rows = 0
        self._threshold: float | None = None  # 10 % of the first error norm
        self._ez0: float | None = None  # the first z error
        self._last_outside: int | None = None  # the last row outside the settle threshold
        self._settle: float | None = 0.0  # t of the row after it (None: not known yet)
        self._crossed: int | None = None  # the row where z first reached z^d
        self._overshoot = 0.0
        self._sq = np.zeros(3)  # Σ e² over t ≥ 10 s
        self._peak = np.zeros(3)
        self._steady = 0
        self._omega_max = -np.inf
        self._saturated = 0

    def add(self, rec: dict[str, np.ndarray]) -> None:
        t = rec["t"]
        if not len(t):
            return
        err = rec["position_d"] - rec["position"]
        norm = np.linalg.norm(err, axis=1)
        if self._threshold is None:
            self._threshold, self._ez0 = SETTLE_FRACTION * norm[0], float(err[0, 2])
        self._settling(t, norm)
        unsteady = t < STEADY_STATE_FROM_S - 1e-9
        self._overshooting(err[:, 2], unsteady)
        steady = err[~unsteady]
        if len(steady):
            self._sq += np.sum(steady * steady, axis=0)
            self._peak = np.maximum(self._peak, np.abs(steady).max(axis=0))
            self._steady += len(steady)
        self._omega_max = max(self._omega_max, float(rec["omega"].max()))
        self._saturated += int(rec["saturated"].sum())
        self.rows += len(t)

    def _settling(self, t: np.ndarray, norm: np.ndarray) -> None:
        """The settle time: the time of the row after the last one outside the threshold."""
        if self._settle is None:  # the previous block ended outside: this block's first row
            self._settle = float(t[0])
        outside = np.nonzero(norm >= self._threshold)[0]
        if len(outside):
            k = int(outside[-1])
            self._last_outside = self.rows + k
            self._settle = float(t[k + 1]) if k + 1 < len(t) else None

    def _overshooting(self, ez: np.ndarray, unsteady: np.ndarray) -> None:
        """The largest excursion past z^d from the first crossing until t = 10 s (the
        crossing row itself counts even if later)."""
        if self._ez0 == 0.0:
            return
        signed = ez / self._ez0  # 1 at start, ≤ 0 once z has passed z^d
        start = 0
        if self._crossed is None:
            crossed = np.nonzero(signed <= 0.0)[0]
            if not len(crossed):
                return
            start = int(crossed[0])
            self._crossed = self.rows + start
            self._overshoot = max(self._overshoot, -float(signed[start]))
        window = signed[start:][unsteady[start:]]
        if len(window):
            self._overshoot = max(self._overshoot, -float(window.min()))

    def result(self) -> dict:
        if self._steady:
            rms = np.sqrt(self._sq / self._steady).tolist()
            peak = self._peak.tolist()
        else:
            rms = peak = None
        return {
            "settle_time_s": self._settle if self.rows else None,
            "overshoot_z": self._overshoot,
            "rms_error_m": rms,
            "peak_error_m": peak,
            "peak_motor_speed": self._omega_max if self.rows else None,
            "motor_saturation_s": float(self._saturated * self.dt),
        }


def _fmt(value, unit: str = "", digits: int = 3) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, list):
        return "[" + ", ".join(f"{v:.{digits}f}" for v in value) + "]" + unit
    return f"{value:.{digits}f}{unit}"


def format_metrics(m: dict, header: str) -> str:
    """The metrics table printed at the end of every run."""
    settle = m.get("settle_time_s")
    rows = [
        (
            "settle time (‖p^e‖ < 10 % of initial)",
            "never" if settle is None else _fmt(settle, " s"),
        ),
        ("overshoot in z", _fmt(100.0 * m["overshoot_z"], " %", 1)),
        ("RMS error after 10 s [x, y, z]", _fmt(m.get("rms_error_m"), " m", 4)),
        ("peak error after 10 s [x, y, z]", _fmt(m.get("peak_error_m"), " m", 4)),
        ("peak motor speed", _fmt(m["peak_motor_speed"], " rad/s", 0)),
        ("time at a motor limit", _fmt(m["motor_saturation_s"], " s")),
    ]
    if m.get("wall_time_s") is not None:
        rows.append(("wall time", _fmt(m["wall_time_s"], " s", 2)))
    if m.get("realtime_factor") is not None:
        rows.append(("real-time factor", _fmt(m["realtime_factor"], "x", 1)))
    width = max(len(name) for name, _ in rows)
    lines = [header, "-" * max(len(header), width + 20)]
    lines += [f"{name:<{width}}  {value}" for name, value in rows]
    return "\n".join(lines)


def format_fleet(report: dict, header: str) -> str:
    """A fleet's table: a row per vehicle (worst axis of the errors), then the plant's
    clock."""
    rows = [("vehicle", "settle s", "RMS m (worst)", "peak m (worst)", "at limit s")]
    for v in report["vehicles"]:
        if "error" in v:
            rows.append((v["name"], v["error"], "", "", ""))
            continue
        settle = v.get("settle_time_s")
        rms, peak = v.get("rms_error_m"), v.get("peak_error_m")
        rows.append((
            v["name"],
            "never" if settle is None else f"{settle:.3f}",
            "n/a" if rms is None else f"{max(rms):.4f}",
            "n/a" if peak is None else f"{max(peak):.4f}",
            f"{v['motor_saturation_s']:.3f}",
        ))  # fmt: skip
    widths = [max(len(r[k]) for r in rows) for k in range(5)]
    lines = [header, "-" * max(len(header), sum(widths) + 8)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    plant = report.get("plant", {})
    keys = ("steps", "sim_s", "wall_s", "missed_deadlines", "jitter_p99_us")
    if plant:
        lines.append("plant: " + ", ".join(f"{k} {plant[k]}" for k in keys if k in plant))
    return "\n".join(lines)


CHATTER_CUTOFF_HZ = 5.0  # the torque above this is chattering


def effort_metrics(rec: dict[str, np.ndarray], dt: float) -> dict:
    """What the control costs, for comparing laws (not part of SPEC §3's set):
    ∫‖τ‖ dt (N m s), ∫u_th dt (N s), and the chattering — the RMS over t ≥ 10 s (the
    take-off left out) of the torque's part above `CHATTER_CUTOFF_HZ` (N m, the torque
    minus its first-order low-pass)."""
    torque, thrust = rec["torque"], rec["thrust"]
    k = min(1.0, 2.0 * np.pi * CHATTER_CUTOFF_HZ * dt)
    low = np.empty_like(torque)
    acc = torque[0].copy()
    for i, row in enumerate(torque):
        acc += k * (row - acc)
        low[i] = acc
    high = (torque - low)[rec["t"] >= STEADY_STATE_FROM_S - 1e-9]
    return {
        "torque_effort_Nms": float(np.sum(np.linalg.norm(torque, axis=1)) * dt),
        "thrust_effort_Ns": float(np.sum(thrust) * dt),
        "chattering_Nm": float(np.sqrt(np.mean(np.sum(high * high, axis=1))))
        if len(high)
        else None,
    }
