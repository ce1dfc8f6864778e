"""Figures of ``aiml experiment hybrid`` (thesis 6.41, 6.42): open loop (dashed) against hybrid control (solid)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from aiml.analysis.experiments.figures import _save, _speed
from aiml.types import Trajectory, error_scale

LABELS = {"open": "pi(x) alone", "hybrid": "pi(x) + lambda feedback"}
STYLES = {"open": "--", "hybrid": "-"}


def grid(result: Mapping[str, np.ndarray], units: str, out: Path) -> Path:
    """Thesis 6.13 against 6.41: targets, reached equilibria and error lines, without and with feedback."""
    scale, unit = error_scale(units)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2), sharex=True, sharey=True)
    targets = result["targets"]
    for ax, mode in zip(axes, ("open", "hybrid"), strict=True):
        reached, error = result[f"reached_{mode}"], result[f"error_{mode}"] * scale
        for t, r in zip(targets, reached, strict=True):
            ax.plot([t[0], r[0]], [t[1], r[1]], "-", color="C3", linewidth=0.8)
        ax.plot(targets[:, 0], targets[:, 1], "o", markerfacecolor="none", markeredgecolor="C0", markersize=5)
        ax.plot(reached[:, 0], reached[:, 1], "x", color="C3", markersize=4)
        ax.set_title(f"{LABELS[mode]}: error {error.mean():.2f} ± {error.std():.2f} {unit}")
        ax.set_aspect("equal")
        ax.set_xlabel(f"x_1 ({units})")
    axes[0].set_ylabel(f"x_2 ({units})")
    return _save(fig, out / "hybrid_grid.png")


def disturbance(
    runs: Mapping[str, Sequence[Trajectory]], forces: np.ndarray, start: float, duration: float, units: str, out: Path
) -> Path:
    """Deviation from the hold position over time and the hand's path, per pulse direction."""
    scale, unit = error_scale(units)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    for mode, trajectories in runs.items():
        for k, tr in enumerate(trajectories):
            dist = np.linalg.norm(tr.x - tr.x[0], axis=1) * scale
            label = f"F = ({forces[k][0]:g}, {forces[k][1]:g}) N" if mode == "hybrid" else None
            axes[0].plot(tr.t, dist, STYLES[mode], color=f"C{k}", linewidth=1.1, label=label)
            axes[1].plot(tr.x[:, 0], tr.x[:, 1], STYLES[mode], color=f"C{k}", linewidth=1.1)
    axes[0].axvspan(start, start + duration, color="0.85", label="pulse")
    axes[0].plot([], [], "k--", label=LABELS["open"])
    axes[0].plot([], [], "k-", label=LABELS["hybrid"])
    axes[0].set_xlabel("time (s)")
    axes[0].set_ylabel(f"||x(t) - x(0)|| ({unit})")
    axes[0].set_title("Deviation under a force pulse during a hold")
    axes[0].legend(fontsize=7)
    first = next(iter(runs.values()))[0]
    axes[1].plot(*first.x[0], "ko", markersize=6)
    axes[1].set_aspect("equal")
    axes[1].set_xlabel(f"x_1 ({units})")
    axes[1].set_ylabel(f"x_2 ({units})")
    axes[1].set_title("Paths (dot: the hold position)")
    return _save(fig, out / "hybrid_disturbance.png")


def trajectories(
    runs: Mapping[str, Sequence[Trajectory]], targets: np.ndarray, centre: np.ndarray, units: str, out: Path
) -> Path:
    """Thesis 6.42a: paths from the equilibrium of pi(centre) to the 8 out-of-center targets."""
    fig, ax = plt.subplots(figsize=(6.4, 5.8))
    for mode, trajectories_ in runs.items():
        for k, tr in enumerate(trajectories_):
            ax.plot(tr.x[:, 0], tr.x[:, 1], STYLES[mode], color=f"C{k % 10}", linewidth=1.1)
    ax.plot(targets[:, 0], targets[:, 1], "o", markerfacecolor="none", markeredgecolor="k", markersize=9)
    ax.plot(*next(iter(runs.values()))[0].x[0], "o", color="C2", markersize=8, label="start")
    ax.plot([], [], "k--", label=LABELS["open"])
    ax.plot([], [], "k-", label=LABELS["hybrid"])
    span = np.ptp(targets, axis=0).max()
    ax.set_xlim(centre[0] - span, centre[0] + span)
    ax.set_ylim(centre[1] - span, centre[1] + span)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x_1 ({units})")
    ax.set_ylabel(f"x_2 ({units})")
    ax.set_title("Out-of-center reaching with and without lambda feedback")
    ax.legend(fontsize=7, loc="lower left")
    return _save(fig, out / "hybrid_trajectories.png")


def velocity(runs: Mapping[str, Sequence[Trajectory]], units: str, out: Path) -> Path:
    """Thesis 6.42b-e: both coordinates and the speed over time, per target."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.0), sharex=True)
    for mode, trajectories_ in runs.items():
        for k, tr in enumerate(trajectories_):
            for dim in range(2):
                axes[dim].plot(tr.t, tr.x[:, dim], STYLES[mode], color=f"C{k % 10}", linewidth=1.0)
            axes[2].plot(tr.t, _speed(tr), STYLES[mode], color=f"C{k % 10}", linewidth=1.0)
    for dim in range(2):
        axes[dim].set_ylabel(f"x_{dim + 1} ({units})")
    axes[2].set_ylabel(f"speed ({units}/s)")
    axes[2].plot([], [], "k--", label=LABELS["open"])
    axes[2].plot([], [], "k-", label=LABELS["hybrid"])
    axes[2].legend(fontsize=7)
    for ax in axes:
        ax.set_xlabel("time after the command switch (s)")
    return _save(fig, out / "hybrid_velocity.png")
