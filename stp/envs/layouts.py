"""Which wall map a task's plans are checked against (None: the task has no walls)."""

from __future__ import annotations

from typing import Protocol

from stp.envs.maze import MAZE_LAYOUTS, MazeLayout


class _MazeTask(Protocol):
    domain: str
    maze: str | None


def task_layout(task: _MazeTask) -> MazeLayout | None:
    """The maze2d or antmaze layout of `task`, in its environment's frame."""
    if task.maze is None:
        return None
    if task.domain == "maze2d":
        return MAZE_LAYOUTS[task.maze]
    if task.domain == "antmaze":
        from stp.envs.antmaze import ANTMAZE_LAYOUTS

        return ANTMAZE_LAYOUTS[task.maze]
    return None
