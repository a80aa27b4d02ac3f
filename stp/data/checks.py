"""Checks of a dataset against the task it is about to train, before any training step.

A file of another task, or H and M that its episodes cannot fill, would otherwise train
for minutes and fail only at evaluation (or never): each is refused in one line here.
"""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np

from stp.data.episodes import DatasetError, Episodes
from stp.tasks import TaskSpec

# A window whose tokens are nearly all padding teaches the planner little: refuse data
# whose longest episode cannot fill a quarter of a plan, warn when most tokens are padding.
MIN_FILLED_SHARE = 0.25
WARN_PADDING_SHARE = 0.9


def check_task_dimensions(task: TaskSpec, episodes: Episodes) -> None:
    """Observation and action sizes must be those of the task's environment."""
    env = task.make_env()
    try:
        obs_dim = gym.spaces.flatdim(env.observation_space)
        action_dim = gym.spaces.flatdim(env.action_space)
    finally:
        env.close()
    if (episodes.obs_dim, episodes.action_dim) != (obs_dim, action_dim):
        raise DatasetError(
            f"{episodes.source}: {episodes.obs_dim}-dim observations and "
            f"{episodes.action_dim}-dim actions, but {task.name} ({task.env_id}) has "
            f"{obs_dim} and {action_dim}; is this file another task's?"
        )


def check_file_task(task: TaskSpec, attrs: dict, source: str) -> None:
    """A file that names its task (ours do) must name this one."""
    named = attrs.get("task")
    if isinstance(named, bytes):
        named = named.decode()
    if named is not None and str(named) != task.name:
        raise DatasetError(
            f"{source}: the file says it holds {named} data, not {task.name}; "
            f"train `{named}` on it, or pass {task.name}'s own file"
        )


def padding_share(lengths: np.ndarray, horizon: int, stride: int) -> float:
    """Share of plan tokens past their episode's end, over all window starts."""
    filled = 0
    for length in lengths.astype(np.int64):
        remaining = length - 1 - np.arange(length)  # steps left after each start
        filled += int(np.minimum(remaining // stride + 1, horizon).sum())
    return 1.0 - filled / (int(lengths.sum()) * horizon)


def check_windows(episodes: Episodes, horizon: int, stride: int) -> None:
    """Refuse H and M that no episode fills a quarter of; warn when windows are mostly padding."""
    span = (horizon - 1) * stride
    longest = int(episodes.lengths.max())
    if longest - 1 < MIN_FILLED_SHARE * span:
        raise DatasetError(
            f"{episodes.source}: H={horizon}, M={stride} plan {span} steps ahead, but the "
            f"longest episode has {longest} steps, not even a quarter of a plan; lower "
            "--horizon or --stride"
        )
    share = padding_share(episodes.lengths, horizon, stride)
    if share > WARN_PADDING_SHARE:
        print(
            f"warning: {episodes.source}: {100 * share:.0f}% of the plan tokens of "
            f"H={horizon}, M={stride} windows fall past their episode's end (padding)",
            file=sys.stderr,
        )
