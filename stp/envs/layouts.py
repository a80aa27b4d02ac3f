"""Which wall map a task's plans are checked against (None: the task has no walls)."""

from __future__ import annotations

from typing import Protocol

from stp.envs.maze import MAZE_LAYOUTS, MazeLayout


class _MazeTask(Protocol):
    @property
    def domain(self) -> str: ...
    @property
    def maze(self) -> str | None: ...
    @property
    def environment(self) -> str | None: ...


def task_layout(task: _MazeTask) -> MazeLayout | None:
    """The maze2d or antmaze layout of `task`, in its environment's frame."""
    if task.maze is None:
        return None
    if task.domain == "maze2d":
        return MAZE_LAYOUTS[task.maze]
    if task.domain == "antmaze":
        return antmaze_layout(task.maze, task.environment or "d4rl")
    return None


def antmaze_layout(maze: str, environment: str = "d4rl") -> MazeLayout:
    """AntMaze's wall map of `maze` in the frame of `environment`: "d4rl" (D4RL's AntMaze,
    stp.envs.antmaze) or "gymnasium-robotics" (stp.envs.gym_antmaze)."""
    if environment == "d4rl":
        from stp.envs.antmaze import ANTMAZE_LAYOUTS

        return ANTMAZE_LAYOUTS[maze]
    if environment == "gymnasium-robotics":
        from stp.envs.gym_antmaze import GYM_ANTMAZE_LAYOUTS

        return GYM_ANTMAZE_LAYOUTS[maze]
    raise ValueError(f"unknown AntMaze environment {environment!r}; use d4rl or gymnasium-robotics")
