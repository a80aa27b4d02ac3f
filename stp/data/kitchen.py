"""Kitchen data from D4RL files or Minari datasets, as the state and reward D4RL uses.

Both sources become the 30-dim state the evaluation environment observes
(`stp.envs.kitchen`): D4RL's 60-dim rows keep their first 30 dims (the positions; the
rest is the task's goal vector), FrankaKitchen-v1's 59-dim rows (Minari) drop the
velocities. Rewards are recomputed as D4RL's: the number of the task's targets satisfied
in each state. D4RL's files hold exactly that (computed on the same state), so for them
nothing changes; Minari's were recorded by FrankaKitchen-v1 without task removal, which
rewards the state after each step (one step later) judged on noise-free positions.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from stp.data.episodes import DatasetError, Episodes
from stp.envs.kitchen import (
    FRANKA_OBS_DIM,
    KITCHEN_STATE_DIM,
    OBS_ELEMENT_GOALS,
    OBS_ELEMENT_INDICES,
    kitchen_state,
    satisfied_task_count,
)
from stp.tasks import TaskSpec

D4RL_KITCHEN_OBS_DIM = 60  # positions (30) + the task's goal vector (30)
GOAL_TOLERANCE = 1e-4  # the goal vector is stored as float32


def kitchen_targets(task: TaskSpec) -> list[str]:
    """The four FrankaKitchen subtasks `task` is scored on."""
    return list(task.env_kwargs["tasks_to_complete"])


def kitchen_task_episodes(task: TaskSpec, episodes: Episodes) -> Episodes:
    """`episodes` of a D4RL kitchen file or Minari kitchen dataset, as `task` trains on them.

    Refuses other observation sizes, and a D4RL file whose goal vector names other
    targets than `task`'s (kitchen-partial's file passed to kitchen-mixed, say).
    """
    observations = episodes.observations
    dim = observations.shape[1]
    if dim == D4RL_KITCHEN_OBS_DIM:
        check_goal_vector(task, observations[:, KITCHEN_STATE_DIM:], episodes.source)
        states = observations[:, :KITCHEN_STATE_DIM]
    elif dim == FRANKA_OBS_DIM:
        states = kitchen_state(observations)
    else:
        raise DatasetError(
            f"{episodes.source}: {dim}-dim observations, but {task.name} reads D4RL's "
            f"{D4RL_KITCHEN_OBS_DIM}-dim kitchen rows or FrankaKitchen-v1's "
            f"{FRANKA_OBS_DIM}-dim ones (Minari); is this file another task's?"
        )
    return dataclasses.replace(
        episodes,
        observations=np.ascontiguousarray(states, dtype=np.float32),
        rewards=satisfied_task_count(states, kitchen_targets(task)),
    )


def goal_vector_targets(goal: np.ndarray) -> list[str]:
    """The subtasks whose goals a D4RL goal vector (30,) holds (it is zero elsewhere)."""
    return [
        name
        for name, indices in OBS_ELEMENT_INDICES.items()
        if np.allclose(goal[indices], OBS_ELEMENT_GOALS[name], atol=GOAL_TOLERANCE)
    ]


def check_goal_vector(task: TaskSpec, goals: np.ndarray, source: str) -> None:
    """A D4RL kitchen file's goal vectors (N, 30) must be constant and name `task`'s targets."""
    if np.abs(goals - goals[0]).max() > GOAL_TOLERANCE:
        raise DatasetError(
            f"{source}: observations[:, 30:60] (D4RL's goal vector) change between rows; "
            "a D4RL kitchen file holds one task's goal there, so the file is not D4RL's"
        )
    found, wanted = goal_vector_targets(goals[0]), kitchen_targets(task)
    if sorted(found) != sorted(wanted):
        raise DatasetError(
            f"{source}: its goal vector names the subtasks {', '.join(found) or 'none'}, "
            f"but {task.name} is scored on {', '.join(wanted)}; pass {task.name}'s own file"
        )
