"""Where Maze2D episodes lose steps: steps off the goal per start cell, STP against the expert.

D4RL's maze2d score is the number of steps spent within 0.5 of the goal, so every step
before arrival (or after leaving) costs score. For each evaluation episode this reads its
start cell (the environment reset with the episode's seed, as the evaluation reset it),
the run's per-episode return from its evaluation JSON (`benchmarks/sweep.py` writes
them), and the waypoint expert's return on the same start. It prints, per start cell,
the mean steps off the goal of STP (over training seeds and episodes) and of the
expert, and the share of STP's lost score that cell accounts for.

    python benchmarks/maze2d_arrivals.py --task maze2d-umaze --root runs/maze2d --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from _common import OUT, table

from stp.envs.layouts import task_layout
from stp.envs.maze import MazeLayout
from stp.evaluation.references import reference_rewards
from stp.planning.config import PlannerConfig
from stp.runs.run_dir import RunPaths, trained_step
from stp.tasks import TaskSpec, get_task


def maze_layout(task: TaskSpec) -> MazeLayout:
    layout = task_layout(task)
    if layout is None:
        raise SystemExit(f"{task.name} is no maze task: use a maze2d-* task")
    return layout


def start_cells(task: TaskSpec, episodes: int, seed: int) -> list[tuple[int, int]]:
    layout = maze_layout(task)
    env = task.make_env()
    cells = []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        row, col = layout.xy_to_cell(obs[:2])
        cells.append((int(row), int(col)))
    env.close()
    return cells


def per_start_cell(
    cells: list[tuple[int, int]],
    lost: np.ndarray,
    expert_lost: np.ndarray,
    goal: tuple[int, int],
) -> list[dict]:
    """One row per start cell: steps off the goal of STP (`lost`, training seeds x
    episodes) and of the expert (`expert_lost`, episodes), and the cell's share of STP's
    lost steps (the shares sum to 1)."""
    rows = []
    for cell in sorted(set(cells)):
        mask = np.array([c == cell for c in cells])
        stp_off, expert_off = float(lost[:, mask].mean()), float(expert_lost[mask].mean())
        rows.append(
            {
                "start cell": str(cell),
                "goal cell": cell == goal,
                "episodes": int(mask.sum()),
                "STP steps off goal": stp_off,
                "expert steps off goal": expert_off,
                "STP - expert": stp_off - expert_off,
                "share of STP's lost steps": float(lost[:, mask].sum() / max(lost.sum(), 1)),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--task", default="maze2d-umaze")
    parser.add_argument("--root", type=Path, default=Path("runs/maze2d"))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--episode-seed", type=int, default=0)
    args = parser.parse_args()
    task = get_task(args.task)
    label = PlannerConfig().resolve(task).label()
    runs = [args.root / f"{args.task}-seed{s}" for s in args.seeds]
    files = [
        RunPaths(run).evaluation(label, trained_step(run), args.episodes, args.episode_seed)
        for run in runs
    ]
    stp_returns = np.array([json.loads(f.read_text())["returns"] for f in files])  # (seeds, eps)
    expert = reference_rewards(task, "expert", args.episodes, args.episode_seed).sum(axis=1)
    cells = start_cells(task, args.episodes, args.episode_seed)
    rows = per_start_cell(
        cells,
        task.episode_length - stp_returns,
        task.episode_length - expert,
        maze_layout(task).goal_cell,
    )
    summary = {
        "STP return": float(stp_returns.mean()),
        "expert return": float(expert.mean()),
        "STP score": float(np.mean([task.normalize_score(r) for r in stp_returns.ravel()])),
        "expert score": float(np.mean([task.normalize_score(r) for r in expert])),
    }
    print(summary)
    print(table(rows))
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"arrivals-{args.task}.json"
    path.write_text(json.dumps({"summary": summary, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
