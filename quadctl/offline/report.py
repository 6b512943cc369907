"""Plots of a flight record, like the paper's figures 3–5 (a)–(d)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from quadctl.record import load

PLOT_POINTS = 10_000  # a record is drawn from at most this many of its steps (every k-th)
STACKED = {"left": 0.11, "right": 0.98, "bottom": 0.07, "top": 0.95, "hspace": 0.12}
SCENE = {"left": 0.0, "right": 1.0, "bottom": 0.02, "top": 0.95}  # a 3-D plot's margins
AXES = ("x", "y", "z")
ANGLES = ("φ (roll)", "θ (pitch)", "ψ (yaw)")


def _title(rec: dict) -> str:
    scenario = rec.get("meta_scenario")
    gains = rec.get("meta_gains")
    parts = []
    if scenario is not None:
        parts.append(f"scenario {int(scenario)}")
    if gains is not None:
        parts.append(f"gains {gains}")
    return ", ".join(parts)


def figure(**options):
    """A new matplotlib figure, drawn by Agg, outside pyplot's registry (matplotlib is
    imported at the first figure: a process that only starts plotting workers never
    imports it)."""
    from matplotlib.figure import Figure

    return Figure(**options)


def draw_report(directory: Path | str) -> list[Path]:
    """Write path3d.png, position.png, attitude.png, inputs.png (and sliding.png, with the
    sliding-mode internals) next to the record (a long flight's drawn from every k-th
    step, at most `PLOT_POINTS`)."""
    rec = load(directory, at_most=PLOT_POINTS)
    drawn = (draw_figure(rec, directory, name) for name in FIGURES)
    return [path for path in drawn if path is not None]


def draw_figure(rec: dict, directory: Path | str, name: str) -> Path | None:
    """One of `FIGURES` of the record `rec`, written to directory/<name>.png (None: no
    sliding-mode internals in the record to draw)."""
    if name == "sliding" and not ("surface" in rec and np.any(rec["surface"])):
        return None
    return _render(rec, name, Path(directory) / f"{name}.png", _title(rec))


def _render(rec: dict, name: str, target, title: str):
    """Figure `name` of `rec` laid out and written to `target` (a path or a file)."""
    return save_figure(_DRAW[name](rec, title), target, SCENE if name == "path3d" else STACKED)


def _path3d(rec: dict, title: str):
    fig = figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*rec["position_d"].T, "--", label="desired $p^d$")
    ax.plot(*rec["position"].T, label="actual $p$")
    ax.set_xlabel("x (E) [m]")
    ax.set_ylabel("y (N) [m]")
    ax.set_zlabel("z (up) [m]")
    ax.set_title(f"(a) 3-D trajectory — {title}")
    ax.legend()
    return fig


def _against(rec: dict, title: str, column: str, labels, desired, actual, units: str, what):
    """Three stacked panels: `column`'s desired against its actual, axis by axis."""
    t = rec["t"]
    fig = figure(figsize=(8, 7))
    axes = fig.subplots(3, 1, sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, rec[f"{column}_d"][:, i], "--", label=desired(i))
        ax.plot(t, rec[column][:, i], label=actual(i))
        ax.set_ylabel(f"{labels[i]} [{units}]")
        ax.legend(loc="upper left")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"{what} — {title}")
    return fig


def _position(rec: dict, title: str):
    return _against(rec, title, "position", AXES, lambda i: f"${AXES[i]}^d$",
                    lambda i: f"${AXES[i]}$", "m", "(b) position p vs p^d")  # fmt: skip


def _attitude(rec: dict, title: str):
    return _against(rec, title, "attitude", ANGLES, lambda i: "desired", lambda i: "actual",
                    "rad", "(c) attitude η vs η^d")  # fmt: skip


def _inputs(rec: dict, title: str):
    t = rec["t"]
    fig = figure(figsize=(8, 8))
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t, rec["thrust"])
    axes[0].set_ylabel("$u_{th}$ [N]")
    for i, name in enumerate(("τ_φ", "τ_θ", "τ_ψ")):
        axes[i + 1].plot(t, rec["torque"][:, i])
        axes[i + 1].set_ylabel(f"{name} [N m]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    sat = rec["saturated"]
    if np.any(sat):
        axes[0].fill_between(t, 0, 1, where=sat, transform=axes[0].get_xaxis_transform(),
                             color="red", alpha=0.15, label="motor at a limit")  # fmt: skip
        axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"(d) thrust and torques (demanded) — {title}")
    return fig


def _gains_of(rec: dict):
    """The record's gains (for β and ε), when its meta names a loadable set."""
    from quadctl.params import ConfigError, load_gains

    try:
        return load_gains(str(rec["meta_gains"]), int(rec.get("meta_scenario", 1)))
    except (KeyError, ConfigError, ValueError):
        return None


def _sliding(rec: dict, title: str):
    """sliding.png: s_o (29) and ξ^e (6) against their boundary layers ±ε, and the
    estimated lumped disturbances Δf̂_o, Δf̂_I against ±β_o, ±β_I — inside the bands the
    reaching conditions (26), (36) hold."""
    t = rec["t"]
    gains = _gains_of(rec)
    panels = (
        ("surface", "$s_o$ [m/s]", "boundary_outer", "ε_o"),
        ("rate_error", "$ξ^e$ [rad/s]", "boundary_inner", "ε_I"),
        ("disturbance_outer", "$Δ\\hat f_o$ [m/s²]", "beta_outer", "β_o"),
        ("disturbance_inner", "$Δ\\hat f_I$ [rad/s²]", "beta_inner", "β_I"),
    )
    fig = figure(figsize=(8, 9))
    axes = fig.subplots(4, 1, sharex=True)
    for ax, (column, label, bound, name) in zip(axes, panels, strict=True):
        for i in range(3):
            ax.plot(t, rec[column][:, i], lw=0.8, label=AXES[i])
        width = getattr(gains, bound) if gains is not None else 0.0
        if width > 0:
            ax.axhspan(-width, width, color="green", alpha=0.12, label=f"±{name} = {width:g}")
        typical = float(np.percentile(np.abs(rec[column]), 99.5))  # a take-off spike aside
        ax.set_ylim(-1.3 * max(width, typical), 1.3 * max(width, typical))
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncol=4)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"sliding-mode internals — {title}")
    return fig


_DRAW = {"path3d": _path3d, "position": _position, "attitude": _attitude,
         "inputs": _inputs, "sliding": _sliding}  # fmt: skip
FIGURES = tuple(_DRAW)  # a flight's, in order


def save_figure(fig, path, margins: dict | None = None):
    """Lay out (with fixed `margins`, as `subplots_adjust` takes them, else tightly: a
    flight's figures are laid out alike and a tight layout would cost a draw more), write
    (110 dpi, a fast PNG compression) a figure to `path` (or a file), returned."""
    if margins is None:
        fig.tight_layout()
    else:
        fig.subplots_adjust(**margins)
    fig.savefig(path, dpi=110, pil_kwargs={"compress_level": 1})
    return path


def draw_fleet(directory: Path | str, names: list[str]) -> Path:
    """fleet.png: every vehicle's true 3-D path (and its reference, dashed) in one plot,
    from the records under directory/<name>/."""
    directory = Path(directory)
    fig = figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    drawn = 0
    for name in names:
        try:
            rec = _record(str(directory / name))  # a worker has it if it drew that vehicle
        except (OSError, KeyError, ValueError):
            continue  # a vehicle that wrote no record
        drawn += 1
        (line,) = ax.plot(*rec["position"].T, label=name)
        ax.plot(*rec["position_d"].T, "--", color=line.get_color(), alpha=0.5)
    ax.set_xlabel("x (E) [m]")
    ax.set_ylabel("y (N) [m]")
    ax.set_zlabel("z (up) [m]")
    ax.set_title(f"the fleet: {len(names)} vehicles (dashed: references)")
    if drawn:
        ax.legend(loc="upper left", fontsize="small")
    return save_figure(fig, directory / "fleet.png", SCENE)


def start_worker(parent: int) -> None:
    """A plotting worker: killed when `parent` dies, deaf to the stop signals a terminal or
    `timeout` sends the whole process group (the parent stops it), yielding the CPU to
    anything else; then warmed up."""
    import os
    import signal

    from quadctl.processes import die_with

    die_with(parent, signal.SIGKILL)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    os.nice(19)
    _warm_up()


def _warm_up() -> None:
    """One small figure of each kind drawn to memory (the first costs several times the
    next)."""
    import io

    t = np.linspace(0.0, 1.0, 50)
    wave = np.sin(np.outer(t, [1.0, 2.0, 3.0]))
    rec = {"t": t, "thrust": t, "torque": wave, "saturated": t > 0.5}
    for column in ("position", "attitude", "surface", "rate_error", "disturbance_outer",
                   "disturbance_inner"):  # fmt: skip
        rec[column] = rec[f"{column}_d"] = wave
    for name in FIGURES:
        _render(rec, name, io.BytesIO(), "")


def draw_one(directory: Path | str, name: str) -> Path | None:
    """A worker's job: one figure of the record in `directory`."""
    return draw_figure(_record(str(directory)), directory, name)


@functools.lru_cache(maxsize=4)
def _record(directory: str) -> dict:
    return load(directory, at_most=PLOT_POINTS)
