"""The campaign spec (a TOML file), checked as strictly as the vehicle TOML, and the draw
of each run's parameters from (campaign seed, run index).

```toml
[campaign]
seed = 1                 # with the run index, draws everything
runs = 1000              # per gain set
scenario = 3
duration = 30.0
gains = ["tuned", "paper"]          # names or TOML paths, as --gains takes them
[criteria]
peak_error_max = 0.1     # m, per axis, after 10 s
[dispersion.mass]
relative_uniform = 0.2   # value × (1 + U(−0.2, 0.2))
[dispersion.motor_time_constant]
uniform = [0.0, 0.02]    # absolute, s
```

Each dispersion takes one distribution: `relative_uniform = r` (nominal × (1 + U(−r, r))),
`relative_normal = σ` (nominal × (1 + N(0, σ²)), clipped to ±3σ), `uniform = [lo, hi]`
or `normal = [mean, σ]` (absolute, clipped to ±3σ). Vector parameters (inertia, drags)
draw each axis on its own. Run i draws from numpy's PCG64 seeded with [seed, i], in the
order of `DISPERSIONS` — the same vehicle for every gain set (paired comparisons), and
any run replayable alone.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from quadctl.control.laws import BSMC, law_names, make_law
from quadctl.params import ConfigError, VehicleParams

#: name → (what it disperses, whether it is per axis, whether an absolute value is allowed)
DISPERSIONS: dict[str, tuple[str, bool, bool]] = {
    "mass": ("vehicle mass, kg", False, True),
    "inertia": ("inertia J per axis, kg m²", True, False),
    "translational_drag": ("translational drag d_p per axis, N s/m", True, False),
    "rotational_drag": ("rotational drag d_η per axis, N m s", True, False),
    "thrust_coefficient": ("rotor thrust coefficient b, N s²", False, True),
    "drag_coefficient": ("rotor torque coefficient d, N m s²", False, True),
    "motor_time_constant": ("first-order motor lag T_m, s", False, True),
    "omega_max": ("motor speed limit ω_max, rad/s", False, True),
    "disturbance_amplitude": ("scale on the scenario disturbance bounds (nominal 1)", False,
                              True),
    "disturbance_correlation": ("scenario III gust correlation time, s (nominal 1)", False, True),
    "position_noise": ("σ of the position the controller sees, m per axis (nominal 0)",
                       False, True),
    "velocity_noise": ("σ of the velocity the controller sees, m/s per axis (nominal 0)",
                       False, True),
    "attitude_noise": ("σ of the attitude the controller sees, rad per axis (nominal 0)",
                       False, True),
    "rate_noise": ("σ of the body rates the controller sees, rad/s per axis (nominal 0)",
                   False, True),
    "state_delay": ("age of the state the controller sees, s, whole periods (nominal 0)",
                    False, True),
}  # fmt: skip
DISTRIBUTIONS = ("relative_uniform", "relative_normal", "uniform", "normal")
#: The defaults of the table's keys: nominal values of the parameters that are not the
#: vehicle's.
NOMINAL = {
    "disturbance_amplitude": 1.0,
    "disturbance_correlation": 1.0,
    "position_noise": 0.0,
    "velocity_noise": 0.0,
    "attitude_noise": 0.0,
    "rate_noise": 0.0,
    "state_delay": 0.0,
}
CAMPAIGN_KEYS = ("seed", "runs", "scenario", "duration", "gains", "substeps")
CRITERIA_KEYS = ("peak_error_max", "settle_time_max")
DEFAULT_PEAK_ERROR_MAX = 0.1


@dataclass(frozen=True)
class Dispersion:
    name: str
    distribution: str
    value: tuple[float, ...]  # r or σ (relative), [lo, hi] or [mean, σ] (absolute)

    def draw(self, rng: np.random.Generator, nominal: float) -> float:
        kind, v = self.distribution, self.value
        if kind == "relative_uniform":
            return nominal * (1.0 + rng.uniform(-v[0], v[0]))
        if kind == "relative_normal":
            return nominal * (1.0 + float(np.clip(rng.normal(0.0, v[0]), -3 * v[0], 3 * v[0])))
        if kind == "uniform":
            return float(rng.uniform(v[0], v[1]))
        mean, sd = v
        return mean + float(np.clip(rng.normal(0.0, sd), -3 * sd, 3 * sd))


@dataclass(frozen=True)
class Criteria:
    peak_error_max: float = DEFAULT_PEAK_ERROR_MAX  # m, every axis, after 10 s
    settle_time_max: float | None = None  # s


@dataclass(frozen=True)
class CampaignSpec:
    path: str
    seed: int
    runs: int
    scenario: int
    duration: float
    gains: tuple[str, ...]
    substeps: int = 1
    criteria: Criteria = Criteria()
    dispersions: tuple[Dispersion, ...] = ()
    tune: dict = field(default_factory=dict)  # the [tune] table, checked by quadctl.campaign.tune

    def law_of(self, name: str, vehicle: VehicleParams, observe: bool = False):
        """The control law of gain set `name`: the paper's with a preset or a gains file
        (a path relative to the spec's folder), or another law by its name alone (its
        shipped gains) or as NAME:FILE (`quadctl.control.laws`)."""
        controller, gains = self.controller_of(name)
        return make_law(controller, vehicle, gains, self.scenario, observe)

    def controller_of(self, name: str) -> tuple[str, str | None]:
        """(law, its gains argument) of gain set `name`."""
        head, colon, tail = name.partition(":")
        if colon and head in law_names():
            return head, self.resolve(tail)
        if name in law_names() and name != BSMC:
            return name, None
        return BSMC, self.resolve(name)

    def resolve(self, name: str) -> str:
        if name in ("paper", "tuned"):
            return name
        path = Path(name)
        return str(path if path.is_absolute() else Path(self.path).parent / path)

    def draw(self, index: int, nominal: VehicleParams) -> dict[str, float]:
        """Run `index`'s drawn values (flattened per axis: inertia_x ...), and the seeds
        of its disturbance and sensor noise."""
        rng = np.random.default_rng([self.seed, index])
        drawn: dict[str, float] = {
            "disturbance_seed": int(rng.integers(0, 2**31 - 1)),
            "sensor_seed": int(rng.integers(0, 2**31 - 1)),
        }
        by_name = {d.name: d for d in self.dispersions}
        for name, (_what, per_axis, _absolute) in DISPERSIONS.items():
            d = by_name.get(name)
            if d is None:
                continue
            base = _nominal(nominal, name)
            if per_axis:
                for axis, b in zip("xyz", base, strict=True):
                    drawn[f"{name}_{axis}"] = d.draw(rng, b)
            else:
                drawn[name] = d.draw(rng, base)
        return drawn


def _nominal(vehicle: VehicleParams, name: str):
    if name in NOMINAL:
        return NOMINAL[name]
    if name == "motor_time_constant":
        return vehicle.motors.time_constant
    if name == "omega_max":
        return vehicle.motors.omega_max
    return getattr(vehicle, name)


def dispersed_vehicle(nominal: VehicleParams, drawn: dict[str, float]) -> VehicleParams:
    """The vehicle the plant flies in a run: the nominal one with the drawn values."""
    changes: dict = {}
    for name in ("mass", "thrust_coefficient", "drag_coefficient"):
        if name in drawn:
            changes[name] = drawn[name]
    for name in ("inertia", "translational_drag", "rotational_drag"):
        if f"{name}_x" in drawn:
            changes[name] = tuple(drawn[f"{name}_{a}"] for a in "xyz")
    motors = {}
    if "motor_time_constant" in drawn:
        motors["time_constant"] = max(0.0, drawn["motor_time_constant"])
    if "omega_max" in drawn:
        motors["omega_max"] = drawn["omega_max"]
    if motors:
        changes["motors"] = replace(nominal.motors, **motors)
    return replace(nominal, **changes)


def _number(value, where: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where}: {key}: expected a finite number, got {value!r}")
    return float(value)


def _only(table, known, where: str, prefix: str) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: {prefix.rstrip('.')}: expected a table")
    for key in table:
        if key not in known:
            raise ConfigError(f"{where}: {prefix}{key}: unknown key (known: {', '.join(known)})")


def _dispersion(name: str, table, where: str) -> Dispersion:
    key = f"dispersion.{name}"
    if name not in DISPERSIONS:
        raise ConfigError(f"{where}: {key}: unknown dispersion (known: {', '.join(DISPERSIONS)})")
    _only(table, DISTRIBUTIONS, where, f"{key}.")
    if len(table) != 1:
        raise ConfigError(f"{where}: {key}: give exactly one of {', '.join(DISTRIBUTIONS)}")
    ((kind, value),) = table.items()
    _what, _per_axis, absolute = DISPERSIONS[name]
    where_key = f"{key}.{kind}"
    if kind.startswith("relative_"):
        v = _number(value, where, where_key)
        if not 0 <= v < 1:
            raise ConfigError(f"{where}: {where_key}: must be in [0, 1), got {value!r}")
        if name in NOMINAL and NOMINAL[name] == 0.0:
            raise ConfigError(f"{where}: {where_key}: {name} is nominally 0: give uniform or "
                              "normal (absolute)")  # fmt: skip
        return Dispersion(name, kind, (v,))
    if not absolute:
        raise ConfigError(f"{where}: {where_key}: {name} is dispersed per axis around its "
                          "nominal value: give relative_uniform or relative_normal")  # fmt: skip
    if not isinstance(value, list) or len(value) != 2:
        raise ConfigError(f"{where}: {where_key}: expected [a, b], got {value!r}")
    a, b = (_number(v, where, where_key) for v in value)
    if kind == "uniform" and not a <= b:
        raise ConfigError(f"{where}: {where_key}: expected lo <= hi, got {value!r}")
    if kind == "normal" and b < 0:
        raise ConfigError(f"{where}: {where_key}: σ must be >= 0, got {value!r}")
    low = a if kind == "uniform" else a - 3 * b
    if low < 0 and name != "disturbance_amplitude":
        raise ConfigError(f"{where}: {where_key}: {name} cannot be negative (its draws reach "
                          f"{low:g})")  # fmt: skip
    if name in ("mass", "thrust_coefficient", "drag_coefficient", "omega_max",
                "disturbance_correlation") and low <= 0:  # fmt: skip
        raise ConfigError(f"{where}: {where_key}: {name} must stay > 0 (its draws reach {low:g})")
    return Dispersion(name, kind, (a, b))


def load_spec(path: str | Path) -> CampaignSpec:
    """The spec of `path`; every problem is one ConfigError naming the file and the key."""
    where = str(path)
    try:
        with open(path, "rb") as fh:
            table = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{where}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    _only(table, ("campaign", "criteria", "dispersion", "tune"), where, "")
    if "campaign" not in table:
        raise ConfigError(f"{where}: campaign: missing table [campaign]")
    c = table["campaign"]
    _only(c, CAMPAIGN_KEYS, where, "campaign.")
    for key in ("seed", "runs", "scenario", "duration", "gains"):
        if key not in c:
            raise ConfigError(f"{where}: campaign.{key}: missing")

    def integer(key: str, low: int) -> int:
        v = c[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ConfigError(f"{where}: campaign.{key}: expected an integer >= {low}, got {v!r}")
        return v

    scenario = integer("scenario", 1)
    if scenario not in (1, 2, 3):
        raise ConfigError(f"{where}: campaign.scenario: expected 1, 2 or 3, got {scenario!r}")
    duration = _number(c["duration"], where, "campaign.duration")
    if duration <= 0:
        raise ConfigError(f"{where}: campaign.duration: must be > 0, got {c['duration']!r}")
    gains = c["gains"]
    if (not isinstance(gains, list) or not gains
            or not all(isinstance(g, str) and g for g in gains)):  # fmt: skip
        raise ConfigError(f"{where}: campaign.gains: expected a list of names or TOML paths")
    if len(set(gains)) != len(gains):
        raise ConfigError(f"{where}: campaign.gains: a gain set is named twice")
    criteria = table.get("criteria", {})
    _only(criteria, CRITERIA_KEYS, where, "criteria.")
    crit = Criteria(
        _positive(criteria, "peak_error_max", where, DEFAULT_PEAK_ERROR_MAX),
        _positive(criteria, "settle_time_max", where, None),
    )
    dispersions = table.get("dispersion", {})
    if not isinstance(dispersions, dict):
        raise ConfigError(f"{where}: dispersion: expected tables [dispersion.NAME]")
    spec = CampaignSpec(
        path=str(Path(path).resolve()),
        seed=integer("seed", 0),
        runs=integer("runs", 1),
        scenario=scenario,
        duration=duration,
        gains=tuple(gains),
        substeps=integer("substeps", 1) if "substeps" in c else 1,
        criteria=crit,
        dispersions=tuple(_dispersion(n, t, where) for n, t in dispersions.items()),
        tune=table.get("tune", {}),
    )
    for name in spec.gains:  # a gain set that cannot load is the spec's error, said now
        try:
            spec.law_of(name, VehicleParams())
        except ConfigError as exc:
            raise ConfigError(f"{where}: campaign.gains: {name}: {exc}") from None
    return spec


def _positive(table: dict, key: str, where: str, default):
    if key not in table:
        return default
    v = _number(table[key], where, f"criteria.{key}")
    if v <= 0:
        raise ConfigError(f"{where}: criteria.{key}: must be > 0, got {table[key]!r}")
    return v
