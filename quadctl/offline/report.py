"""Plots of a flight record, like the paper's figures 3–5 (a)–(d)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from quadctl.record import load

PLOT_POINTS = 30_000  # a record is drawn from at most this many of its steps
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


def draw_report(directory: Path | str) -> list[Path]:
    """Write path3d.png, position.png, attitude.png and inputs.png next to the record (a
    long flight's drawn from every k-th step, at most `PLOT_POINTS`)."""
    directory = Path(directory)
    rec = load(directory, at_most=PLOT_POINTS)
    t, p, pd = rec["t"], rec["position"], rec["position_d"]
    title = _title(rec)
    written = []

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*pd.T, "--", label="desired $p^d$")
    ax.plot(*p.T, label="actual $p$")
    ax.set_xlabel("x (E) [m]")
    ax.set_ylabel("y (N) [m]")
    ax.set_zlabel("z (up) [m]")
    ax.set_title(f"(a) 3-D trajectory — {title}")
    ax.legend()
    written.append(save_figure(fig, directory / "path3d.png", SCENE))

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for i, ax in enumerate(axes):
        ax.plot(t, pd[:, i], "--", label=f"${AXES[i]}^d$")
        ax.plot(t, p[:, i], label=f"${AXES[i]}$")
        ax.set_ylabel(f"{AXES[i]} [m]")
        ax.legend(loc="upper left")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"(b) position p vs p^d — {title}")
    written.append(save_figure(fig, directory / "position.png", STACKED))

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for i, ax in enumerate(axes):
        ax.plot(t, rec["attitude_d"][:, i], "--", label="desired")
        ax.plot(t, rec["attitude"][:, i], label="actual")
        ax.set_ylabel(f"{ANGLES[i]} [rad]")
        ax.legend(loc="upper left")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"(c) attitude η vs η^d — {title}")
    written.append(save_figure(fig, directory / "attitude.png", STACKED))

    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 8))
    axes[0].plot(t, rec["thrust"])
    axes[0].set_ylabel("$u_{th}$ [N]")
    for i, name in enumerate(("τ_φ", "τ_θ", "τ_ψ")):
        axes[i + 1].plot(t, rec["torque"][:, i])
        axes[i + 1].set_ylabel(f"{name} [N m]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    sat = rec["saturated"]
    if np.any(sat):
        axes[0].fill_between(
            t,
            0,
            1,
            where=sat,
            transform=axes[0].get_xaxis_transform(),
            color="red",
            alpha=0.15,
            label="motor at a limit",
        )
        axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"(d) thrust and torques (demanded) — {title}")
    written.append(save_figure(fig, directory / "inputs.png", STACKED))
    if "surface" in rec and np.any(rec["surface"]):
        written.append(_draw_sliding(rec, directory, title))
    return written


def _gains_of(rec: dict):
    """The record's gains (for β and ε), when its meta names a loadable set."""
    from quadctl.params import ConfigError, load_gains

    try:
        return load_gains(str(rec["meta_gains"]), int(rec.get("meta_scenario", 1)))
    except (KeyError, ConfigError, ValueError):
        return None


def _draw_sliding(rec: dict, directory: Path, title: str) -> Path:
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
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 9))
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
    return save_figure(fig, directory / "sliding.png", STACKED)


def save_figure(fig, path: Path, margins: dict | None = None) -> Path:
    """Lay out (with fixed `margins`, as `subplots_adjust` takes them, else tightly: a
    flight's figures are laid out alike and a tight layout would cost a draw more), write
    (110 dpi, a fast PNG compression) and close a figure."""
    if margins is None:
        fig.tight_layout()
    else:
        fig.subplots_adjust(**margins)
    fig.savefig(path, dpi=110, pil_kwargs={"compress_level": 1})
    plt.close(fig)
    return path


def draw_fleet(directory: Path | str, names: list[str]) -> Path:
    """fleet.png: every vehicle's true 3-D path (and its reference, dashed) in one plot,
    from the records under directory/<name>/."""
    directory = Path(directory)
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    drawn = 0
    for name in names:
        try:
            rec = load(directory / name, at_most=PLOT_POINTS)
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
