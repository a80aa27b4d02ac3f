"""Maze pictures: walls, executed paths and the candidate plans at chosen steps."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from stp.atomic import atomic_write
from stp.envs.maze import MazeLayout
from stp.planning.feasibility import feasibility_penalty
from stp.planning.planner import PlanStep


def draw_walls(ax: plt.Axes, layout: MazeLayout) -> None:
    ax.imshow(
        layout.walls,
        cmap="Greys",
        extent=layout.extent(),
        origin=layout.image_origin,
        vmin=0,
        vmax=1.5,
        interpolation="nearest",
    )
    goal = layout.goal_xy
    ax.add_patch(plt.Circle(tuple(goal), 0.5, color="tab:green", alpha=0.3))
    ax.set_xlim(*layout.extent()[:2])
    ax.set_ylim(*layout.extent()[2:])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def legend_handles() -> list:
    """What each colour and mark of `plot_rollouts` means."""
    return [
        Line2D([], [], color="black", lw=1.5, label="executed path"),
        Line2D([], [], color="black", marker="o", lw=0, label="start"),
        Patch(color="tab:green", alpha=0.3, label="goal (reward within 0.5)"),
        Line2D([], [], color="tab:blue", lw=0.8, label="feasible candidate plan"),
        Line2D([], [], color="tab:red", lw=0.8, label="candidate touching a wall"),
        Line2D([], [], color="tab:orange", lw=2, marker=".", label="selected plan"),
    ]


def plot_rollouts(
    layout: MazeLayout,
    paths: np.ndarray,
    recorded: dict[int, PlanStep],
    title: str,
    out: Path,
    episodes: int = 4,
) -> Path:
    """One panel per episode: executed path, and the candidates of recorded steps
    (selected plan bold, plans through walls red)."""
    episodes = min(episodes, len(paths), *(len(plan.best) for plan in recorded.values()))
    fig, axes = plt.subplots(1, episodes, figsize=(3.2 * episodes, 3.4), squeeze=False)
    for e, ax in enumerate(axes[0]):
        draw_walls(ax, layout)
        for _, plan in sorted(recorded.items()):
            candidates = plan.candidates[e, ..., :2]  # (C, H, 2)
            infeasible = feasibility_penalty(layout, candidates) > 0  # the paper's rule
            for c, xy in enumerate(candidates):
                ax.plot(
                    xy[:, 0],
                    xy[:, 1],
                    lw=0.6,
                    alpha=0.35,
                    color="tab:red" if infeasible[c] else "tab:blue",
                )
            best = candidates[plan.best[e]]
            ax.plot(best[:, 0], best[:, 1], lw=2.0, color="tab:orange", marker=".", ms=3)
        ax.plot(paths[e, :, 0], paths[e, :, 1], lw=1.5, color="black")
        ax.plot(*paths[e, 0, :2], "o", color="black", ms=5)
    fig.suptitle(title, fontsize=9)
    fig.legend(handles=legend_handles(), loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    try:
        atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=110, format="png"), suffix=".png")
    finally:
        plt.close(fig)
    return out
