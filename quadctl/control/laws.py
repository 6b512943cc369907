"""The control laws a flight can fly, by name.

`bsmc` is the paper's cascade (`quadctl.control.cascade`, gains `paper`, `tuned` or a
file, by scenario case). Every other law is a module of this package listed in `BASELINES`
that defines `NAME`, `GAINS` (its gains dataclass) and `LAW` (`LAW(vehicle, gains)` with
`reset(state, ref)`, `step(state, ref) → ControlOutput` and `sliding(out)`), with its
gains shipped as `quadctl/data/gains_<NAME>.toml` and loaded as strictly as every
parameter file: a new law is one module, one TOML and one line of the table.
"""

from __future__ import annotations

from types import ModuleType

from quadctl.control import pid, se3
from quadctl.params import (
    GAIN_PRESETS,
    ConfigError,
    VehicleParams,
    load_gains,
    load_law_gains,
    shipped,
)

BSMC = "bsmc"


BASELINES: dict[str, ModuleType] = {pid.NAME: pid, se3.NAME: se3}  # the law table


def law_names() -> tuple[str, ...]:
    return (BSMC, *sorted(BASELINES))


def load_law_gains_of(name: str, gains: str | None, scenario: int = 1):
    """The gains of law `name` (bsmc: a preset or a file, default tuned, by scenario case;
    the others: a file, default their shipped TOML)."""
    if name == BSMC:
        return load_gains(gains or "tuned", scenario)
    module = law_module(name)
    if gains in GAIN_PRESETS:
        raise ConfigError(f"--gains {gains} is a preset of bsmc; {name} takes a TOML file "
                          f"(default {shipped(f'gains_{name}.toml')})")  # fmt: skip
    return load_law_gains(
        module.GAINS, gains if gains is not None else shipped(f"gains_{name}.toml")
    )


def build_law(name: str, vehicle: VehicleParams, gains, observe: bool = True):
    """Law `name` for `vehicle` with its gains object."""
    if name == BSMC:
        from quadctl.control.cascade import CascadedController

        return CascadedController(vehicle, gains, observe)
    return law_module(name).LAW(vehicle, gains)


def make_law(name: str, vehicle: VehicleParams, gains: str | None, scenario: int = 1,
             observe: bool = True):  # fmt: skip
    """Law `name` for `vehicle` with the gains `gains` names (`load_law_gains_of`)."""
    return build_law(name, vehicle, load_law_gains_of(name, gains, scenario), observe)


def law_module(name: str) -> ModuleType:
    module = BASELINES.get(name)
    if module is None:
        raise ConfigError(f"unknown controller {name!r} (known: {', '.join(law_names())})")
    return module
