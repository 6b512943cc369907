"""Plots of a flight record, like the paper's figures 3–5 (a)–(d)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from quadctl.record import load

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
    """Write path3d.png, position.png, attitude.png and inputs.png next to the record."""
    directory = Path(directory)
    rec = load(directory)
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
    written.append(_save(fig, directory / "path3d.png"))

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for i, ax in enumerate(axes):
        ax.plot(t, pd[:, i], "--", label=f"${AXES[i]}^d$")
        ax.plot(t, p[:, i], label=f"${AXES[i]}$")
        ax.set_ylabel(f"{AXES[i]} [m]")
        ax.legend(loc="upper left")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"(b) position p vs p^d — {title}")
    written.append(_save(fig, directory / "position.png"))

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for i, ax in enumerate(axes):
        ax.plot(t, rec["attitude_d"][:, i], "--", label="desired")
        ax.plot(t, rec["attitude"][:, i], label="actual")
        ax.set_ylabel(f"{ANGLES[i]} [rad]")
        ax.legend(loc="upper left")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"(c) attitude η vs η^d — {title}")
    written.append(_save(fig, directory / "attitude.png"))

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
    written.append(_save(fig, directory / "inputs.png"))
    return written


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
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
            rec = load(directory / name)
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
    return _save(fig, directory / "fleet.png")
