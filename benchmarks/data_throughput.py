"""Maze2D generation transitions/s per maze, and window batches/s on maze2d-large."""

from __future__ import annotations

import argparse
import time

import torch
from _common import save, table

from stp.data.generate.maze import generate_maze2d
from stp.data.generation import generate_if_missing
from stp.data.sources import load_task_episodes
from stp.data.windows import WindowDataset
from stp.envs.maze import MAZE_LAYOUTS
from stp.tasks import get_task


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=100_000, help="transitions per maze")
    parser.add_argument("--batches", type=int, default=300, help="window batches timed")
    args = parser.parse_args()
    rows = []
    for maze in ("umaze", "medium", "large"):
        tick = time.perf_counter()
        generate_maze2d(MAZE_LAYOUTS[maze], args.steps, seed=0, max_path_steps=800, progress=False)
        seconds = time.perf_counter() - tick
        rows.append(
            {
                "measure": f"generate maze2d-{maze}",
                "count": args.steps,
                "seconds": seconds,
                "per_second": args.steps / seconds,
            }
        )
    task = get_task("maze2d-large")
    generate_if_missing(task, args.steps, progress=False)
    episodes = load_task_episodes(task, num_transitions=args.steps)
    dataset = WindowDataset(episodes, task.horizon, task.stride, task.discount, True)
    generator = torch.Generator().manual_seed(0)
    tick = time.perf_counter()
    for _ in range(args.batches):
        dataset.sample(256, generator)
    seconds = time.perf_counter() - tick
    rows.append(
        {
            "measure": "window batches B=256, maze2d-large",
            "count": args.batches,
            "seconds": seconds,
            "per_second": args.batches / seconds,
        }
    )
    print(table(rows))
    print(f"saved {save('data_throughput', rows)}")


if __name__ == "__main__":
    main()
