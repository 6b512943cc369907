"""Parameters, in one place: typed dataclasses loaded from TOML with tomllib.

`VehicleParams` is Table 1 of the paper plus motor limits and lag; `Gains` is Table 2 plus the
implementation choices the paper leaves open (boundary layers, command filter, anti-windup,
tilt guard, control rate). Shipped defaults live in `quadctl/data/`. Every loader error is a
`ConfigError` whose message names the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

#: A plant replaces a command that arrived longer ago than this (simulated seconds) by
#: motors off, as PX4's Gazebo plugin does; the controller's prediction knows it too.
COMMAND_TIMEOUT_S = 0.2

Vec3 = tuple[float, float, float]


class ConfigError(ValueError):
    """A parameter file that cannot be used; the message names the file and the key."""


def _positive(x: float) -> bool:
    return x > 0


def _non_negative(x: float) -> bool:
    return x >= 0


def _check(rule, text: str) -> dict:
    return {"rule": rule, "text": text}


#: Field metadata for the gains of the laws of `quadctl.control` (their own dataclasses).
POSITIVE = _check(_positive, "must be > 0")
NON_NEGATIVE = _check(_non_negative, "must be >= 0")


@dataclass(frozen=True)
class MotorParams:
    omega_min: float = field(default=0.0, metadata=_check(_non_negative, "must be >= 0"))
    omega_max: float = field(default=1100.0, metadata=_check(_positive, "must be > 0"))
    time_constant: float = field(default=0.0, metadata=_check(_non_negative, "must be >= 0"))
    idle_speed: float = field(default=190.0, metadata=_check(_non_negative, "must be >= 0"))


@dataclass(frozen=True)
class LimitParams:
    """Kinematic limits used to time waypoint and setpoint trajectories, and the radius
    within which a waypoint path passes each corner (0: stop at each waypoint)."""

    max_speed: float = field(default=5.0, metadata=_check(_positive, "must be > 0"))
    max_accel: float = field(default=4.0, metadata=_check(_positive, "must be > 0"))
    takeoff_speed: float = field(default=1.0, metadata=_check(_positive, "must be > 0"))
    land_speed: float = field(default=0.7, metadata=_check(_positive, "must be > 0"))
    acceptance_radius: float = field(default=0.2, metadata=_check(_non_negative, "must be >= 0"))


@dataclass(frozen=True)
class GroundParams:
    """The ground plane z = height the plant stands on (SPEC §7): no penetration, no
    bounce, Coulomb friction, and a vehicle pressed onto it settles level on its legs."""

    enabled: bool = True
    height: float = 0.0  # m, world z of the plane
    friction: float = field(default=0.8, metadata=_check(_non_negative, "must be >= 0"))
    level_time: float = field(default=0.05, metadata=_check(_positive, "must be > 0"))


@dataclass(frozen=True)
class VehicleParams:
    """Quadrotor model of eqs. (1)–(5); defaults are Table 1."""

    mass: float = field(default=0.47, metadata=_check(_positive, "must be > 0"))
    gravity: float = field(default=9.81, metadata=_check(_positive, "must be > 0"))
    arm_length: float = field(default=0.225, metadata=_check(_positive, "must be > 0"))
    inertia: Vec3 = field(
        default=(4.9e-3, 4.9e-3, 8.8e-3), metadata=_check(_positive, "must be > 0")
    )
    rotor_inertia: float = field(default=3.4e-5, metadata=_check(_non_negative, "must be >= 0"))
    thrust_coefficient: float = field(default=2.9e-6, metadata=_check(_positive, "must be > 0"))
    drag_coefficient: float = field(default=1.14e-7, metadata=_check(_positive, "must be > 0"))
    translational_drag: Vec3 = field(
        default=(4.001e-7, 4.001e-7, 4.001e-7), metadata=_check(_non_negative, "must be >= 0")
    )
    rotational_drag: Vec3 = field(
        default=(6.01e-5, 6.01e-5, 6.01e-5), metadata=_check(_non_negative, "must be >= 0")
    )
    rotor_angles_deg: tuple[float, float, float, float] = (0.0, -90.0, 180.0, 90.0)
    rotor_spin: tuple[int, int, int, int] = field(
        default=(1, -1, 1, -1), metadata=_check(lambda s: s in (-1, 1), "must be +1 or -1")
    )
    motors: MotorParams = MotorParams()
    limits: LimitParams = LimitParams()
    ground: GroundParams = GroundParams()

    @property
    def hover_omega(self) -> float:
        """ω_h = √(mg / 4b), the motor speed that holds the vehicle in hover."""
        return math.sqrt(self.mass * self.gravity / (4.0 * self.thrust_coefficient))

    @property
    def max_thrust(self) -> float:
        return 4.0 * self.thrust_coefficient * self.motors.omega_max**2


@dataclass(frozen=True)
class Gains:
    """Controller gains: Table 2 and the implementation choices of the README."""

    gamma: Vec3 = field(default=(5.0, 5.0, 5.0), metadata=_check(_positive, "must be > 0"))
    alpha1: float = field(default=5.0, metadata=_check(_positive, "must be > 0"))
    alpha2: float = field(default=5.0, metadata=_check(_positive, "must be > 0"))
    phi_e_gain: float = field(default=1.0, metadata=_check(_positive, "must be > 0"))
    beta_inner: float = field(default=0.01, metadata=_check(_non_negative, "must be >= 0"))
    beta_outer: float = field(default=0.01, metadata=_check(_non_negative, "must be >= 0"))
    boundary_inner: float = field(default=0.0, metadata=_check(_non_negative, "must be >= 0"))
    boundary_outer: float = field(default=0.0, metadata=_check(_non_negative, "must be >= 0"))
    filter_bandwidth: float = field(default=50.0, metadata=_check(_positive, "must be > 0"))
    integral_limit: float = field(default=10.0, metadata=_check(_positive, "must be > 0"))
    integral_band: float = field(default=1000.0, metadata=_check(_positive, "must be > 0"))
    max_tilt_deg: float = field(
        default=80.0, metadata=_check(lambda x: 0 < x < 90, "must be in (0, 90)")
    )
    max_thrust_fraction: float = field(
        default=1.0, metadata=_check(lambda x: 0 < x <= 1, "must be in (0, 1]")
    )
    control_rate: float = field(default=500.0, metadata=_check(_positive, "must be > 0"))
    # Beyond the paper (README, "The robust law"): the share of the disturbance observer's
    # Δf̂_o taken off the ISMC's demand Ê (0: the paper's law, the observer passive).
    disturbance_feedforward: float = field(
        default=0.0, metadata=_check(lambda x: 0 <= x <= 1, "must be in [0, 1]")
    )
    # Beyond the paper: η^d rate-limited (rad/s) into the command filter (0: no limit).
    filter_rate_limit: float = field(default=0.0, metadata=_check(_non_negative, "must be >= 0"))


def _coerce(value: Any, annotation: str, key: str, where: str) -> Any:
    """Check one TOML value against its dataclass annotation (as a string, PEP 563)."""

    def bad(expected: str) -> ConfigError:
        return ConfigError(f"{where}: {key}: expected {expected}, got {value!r}")

    def number(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise bad("a number")
        if not math.isfinite(v):
            raise bad("a finite number")
        return float(v)

    if annotation == "float":
        return number(value)
    if annotation == "bool":
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if annotation.startswith("tuple[") or annotation == "Vec3":
        n = 3 if annotation == "Vec3" else annotation.count(",") + 1
        if not isinstance(value, list) or len(value) != n:
            raise bad(f"a list of {n} numbers")
        if "int" in annotation:
            if any(isinstance(v, bool) or not isinstance(v, int) for v in value):
                raise bad(f"a list of {n} integers")
            return tuple(value)
        return tuple(number(v) for v in value)
    raise AssertionError(f"unsupported annotation {annotation}")  # a programming error


def _build(cls, table: dict, where: str, prefix: str = ""):
    """Make `cls` from a TOML table: unknown keys and impossible values are ConfigErrors."""
    known = {f.name: f for f in fields(cls)}
    values = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if key not in known:
            raise ConfigError(f"{where}: {name}: unknown key (known: {', '.join(known)})")
        f = known[key]
        if f.type in _TABLES:
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: {name}: expected a table")
            values[key] = _build(_TABLES[f.type], value, where, prefix=f"{name}.")
            continue
        coerced = _coerce(value, f.type, name, where)
        rule = f.metadata.get("rule")
        if rule is not None:
            items = coerced if isinstance(coerced, tuple) else (coerced,)
            if not all(rule(v) for v in items):
                raise ConfigError(f"{where}: {name}: {f.metadata['text']}, got {value!r}")
        values[key] = coerced
    obj = cls(**values)
    if cls is MotorParams and obj.omega_min >= obj.omega_max:
        raise ConfigError(f"{where}: {prefix}omega_min: must be below omega_max")
    return obj


_TABLES = {"MotorParams": MotorParams, "LimitParams": LimitParams, "GroundParams": GroundParams}


def _read_toml(path: Path | str) -> tuple[dict, str]:
    where = str(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh), where
    except FileNotFoundError:
        raise ConfigError(f"{where}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None


def _shipped(name: str) -> Path:
    return Path(str(resources.files("quadctl") / "data" / name))


def load_vehicle(path: Path | str | None = None) -> VehicleParams:
    """The vehicle of `path`, or Table 1 (the shipped default) when `path` is None."""
    table, where = _read_toml(path if path is not None else _shipped("vehicle_default.toml"))
    return _build(VehicleParams, table, where)


def load_law_gains(cls, path: Path | str):
    """A law's gains dataclass `cls` from a TOML file, as strictly as every other file."""
    table, where = _read_toml(path)
    return _build(cls, table, where)


def shipped(name: str) -> Path:
    """A file shipped in quadctl/data/."""
    return _shipped(name)


GAIN_PRESETS = ("paper", "tuned")
LIVE_HZ = 30.0  # a live view's publications per wall-clock second (--foxglove)
ESTIMATOR_SOURCES = ("auto", "accelerometer", "model")  # what a flight computer estimates from


def load_gains(choice: str = "tuned", case: int = 1) -> Gains:
    """Gains for scenario `case`: preset `paper` (Table 2's column) or `tuned`, or a TOML file.

    A gains file holds the common keys at top level and optional `[case.N]` tables that
    override them for scenario N.
    """
    path = _shipped(f"gains_{choice}.toml") if choice in GAIN_PRESETS else Path(choice)
    table, where = _read_toml(path)
    cases = table.pop("case", {})
    if (
        not isinstance(cases, dict)
        or any(k not in ("1", "2", "3") for k in cases)
        or any(not isinstance(v, dict) for v in cases.values())
    ):
        raise ConfigError(f"{where}: case: expected tables [case.1], [case.2] or [case.3]")
    base = _build(Gains, table, where)
    override = cases.get(str(case), {})
    if not override:
        return base
    patch = _build(Gains, override, where, prefix=f"case.{case}.")
    changed = {k: getattr(patch, k) for k in override}
    return replace(base, **changed)
