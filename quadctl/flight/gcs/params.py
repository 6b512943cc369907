"""The parameter microservice (SPEC §7): the gains and a few limits as MAVLink parameters.

Every parameter is REAL32 with a name of at most 16 characters (PX4's names where PX4 has
the same quantity, so ground stations show familiar ones), listed with its index and the
count (MAVSDK waits for all of them by index and hangs otherwise). A PARAM_SET inside the
parameter's range takes effect at the next control step, bumplessly (the control law keeps
its sliding surface, `CascadedController.set_gains`); one outside is refused: the echo
carries the old value and a STATUSTEXT says why. With a parameters file (`--params FILE`,
TOML `[params] NAME = value`) the values are loaded at the start and every accepted set is
written back to it.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from quadctl.commands import Notice

NAME_LEN = 16


@dataclass(frozen=True)
class Parameter:
    name: str
    text: str
    low: float  # the range a set must fall in (inclusive)
    high: float
    get: Callable[[object], float]  # of the FlightComputer
    set: Callable[[object, float], None]


def _gain(field: str, axis: int | None = None):
    def get(fc) -> float:
        value = getattr(fc.gains, field)
        return float(value[axis] if axis is not None else value)

    def put(fc, value: float) -> None:
        if axis is None:
            new = value
        else:
            new = list(getattr(fc.gains, field))
            new[axis] = value
            new = tuple(new)
        fc.set_gains(replace(fc.gains, **{field: new}))

    return get, put


def _limit(field: str):
    def get(fc) -> float:
        return float(getattr(fc.limits, field))

    def put(fc, value: float) -> None:
        fc.set_limits(replace(fc.limits, **{field: value}))

    return get, put


def _attribute(path: str):
    owner, name = path.split(".")

    def get(fc) -> float:
        value = getattr(getattr(fc, owner) if owner != "fc" else fc, name)
        return math.nan if value is None else float(value)

    def put(fc, value: float) -> None:
        setattr(getattr(fc, owner) if owner != "fc" else fc, name, value)

    return get, put


def _p(name: str, text: str, low: float, high: float, accessors) -> Parameter:
    assert len(name) <= NAME_LEN, name
    return Parameter(name, text, low, high, *accessors)


PARAMETERS: tuple[Parameter, ...] = (
    _p("ATT_GAMMA_R", "BSMC Γ, roll (13)", 0.1, 200.0, _gain("gamma", 0)),
    _p("ATT_GAMMA_P", "BSMC Γ, pitch (13)", 0.1, 200.0, _gain("gamma", 1)),
    _p("ATT_GAMMA_Y", "BSMC Γ, yaw (13)", 0.1, 200.0, _gain("gamma", 2)),
    _p("ATT_C", "BSMC gain on φ^e (19)", 0.1, 500.0, _gain("phi_e_gain")),
    _p("ATT_BETA", "BSMC switching gain β_I (25)", 0.0, 50.0, _gain("beta_inner")),
    _p("ATT_EPS", "BSMC boundary layer, rad/s", 0.0, 10.0, _gain("boundary_inner")),
    _p("POS_ALPHA1", "ISMC α1 (29)", 0.1, 1000.0, _gain("alpha1")),
    _p("POS_ALPHA2", "ISMC α2 (29)", 0.1, 100.0, _gain("alpha2")),
    _p("POS_BETA", "ISMC switching gain β_o (33)", 0.0, 50.0, _gain("beta_outer")),
    _p("POS_EPS", "ISMC boundary layer, m/s", 0.0, 10.0, _gain("boundary_outer")),
    _p("POS_INT_LIM", "ISMC ∫p^e clamp, m s", 0.01, 100.0, _gain("integral_limit")),
    _p("POS_INT_BAND", "ISMC ∫p^e runs within, m", 0.01, 1000.0, _gain("integral_band")),
    _p("POS_DOB_FF", "Δf̂_o share fed forward", 0.0, 1.0, _gain("disturbance_feedforward")),
    _p("CMD_FILT_BW", "command filter bandwidth, rad/s", 1.0, 500.0, _gain("filter_bandwidth")),
    _p("MPC_TILTMAX_AIR", "tilt limit, deg", 5.0, 85.0, _gain("max_tilt_deg")),
    _p("MPC_THR_MAX", "thrust limit, share of the motors'", 0.1, 1.0, _gain("max_thrust_fraction")),
    _p("MPC_XY_VEL_MAX", "speed limit of plans, m/s", 0.1, 30.0, _limit("max_speed")),
    _p("MPC_ACC_HOR_MAX", "acceleration limit of plans, m/s²", 0.1, 20.0, _limit("max_accel")),
    _p("MPC_TKO_SPEED", "takeoff climb speed, m/s", 0.1, 5.0, _limit("takeoff_speed")),
    _p("MPC_LAND_SPEED", "landing descent speed, m/s", 0.1, 3.0, _limit("land_speed")),
    _p("NAV_ACC_RAD", "waypoint acceptance radius, m", 0.0, 50.0, _limit("acceptance_radius")),
    _p("MPC_XY_CRUISE", "goto/mission speed, m/s", 0.1, 30.0, _attribute("fc.cruise")),
    _p("MIS_TAKEOFF_ALT", "takeoff height, m", 0.5, 100.0, _attribute("commander.takeoff_height")),
    _p("RTL_RETURN_ALT", "RTL climbs to, m", 0.5, 100.0, _attribute("commander.rtl_height")),
)  # fmt: skip
BY_NAME = {p.name: p for p in PARAMETERS}


class ParamError(ValueError):
    """A parameters file that cannot be used: one line naming the file and the name."""


class ParameterStore:
    """Values set by name (from `--params FILE` and PARAM_SET), applied to each new flight
    computer, and written back to the file."""

    def __init__(self, path: str | Path | None = None):
        self.path = Path(path) if path is not None else None
        self.values: dict[str, float] = {}
        if self.path is not None and self.path.exists():
            self.values = load(self.path)

    def apply(self, fc) -> None:
        """The loaded values onto a new flight; one it cannot take (a gain of the paper's
        law while another flies) is said as a notice and left out."""
        for name, value in self.values.items():
            try:
                BY_NAME[name].set(fc, value)
            except ValueError as exc:
                fc.notices.append((Notice.PARAMS, f"{name} = {value:g} not applied: {exc}"))

    def set(self, fc, name: str, value: float) -> str | None:
        """Set `name` to `value` on `fc`: None, or why not (nothing changes then)."""
        p = BY_NAME.get(name)
        if p is None:
            return f"{name}: no such parameter"
        if not math.isfinite(value) or not p.low <= value <= p.high:
            return f"{name}: {value:g} is outside [{p.low:g}, {p.high:g}] ({p.text})"
        try:
            p.set(fc, value)
        except ValueError as exc:
            return f"{name}: {exc}"
        self.values[name] = value
        self._save()
        return None

    def _save(self) -> None:
        if self.path is None:
            return
        lines = ["# quadctl parameters (PARAM_SET writes them here)\n", "[params]\n"]
        lines += [f"{name} = {value!r}\n" for name, value in sorted(self.values.items())]
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text("".join(lines))
        os.replace(tmp, self.path)


def load(path: Path) -> dict[str, float]:
    """A parameters file: `[params]` with NAME = number, each in its range."""
    try:
        table = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ParamError(f"{path}: not a parameters file: {exc}") from None
    unknown = set(table) - {"params"}
    if unknown:
        raise ParamError(f"{path}: {sorted(unknown)[0]}: unknown table (expected [params])")
    values = {}
    for name, value in table.get("params", {}).items():
        p = BY_NAME.get(name)
        if p is None:
            raise ParamError(f"{path}: {name}: no such parameter")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamError(f"{path}: {name}: expected a number, got {value!r}")
        if not math.isfinite(value) or not p.low <= value <= p.high:
            raise ParamError(f"{path}: {name}: {value!r} is outside [{p.low:g}, {p.high:g}]")
        values[name] = float(value)
    return values
