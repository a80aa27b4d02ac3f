"""Returns of the waypoint expert and a random policy, to check D4RL's reference scores.

D4RL normalises maze2d by a random policy (0) and its waypoint expert (100). Running
both here on our environment shows how far our scores can be compared with D4RL's.
"""

from __future__ import annotations

import numpy as np

from stp.envs.maze import MAZE_LAYOUTS
from stp.envs.maze_controller import WaypointController
from stp.evaluation.scores import ScoreSummary, summarize
from stp.tasks import TaskSpec

REFERENCE_POLICIES = ("expert", "random")


def reference_rewards(task: TaskSpec, policy: str, episodes: int, seed: int = 0) -> np.ndarray:
    """(episodes, T) per-step rewards of the waypoint expert or a uniform random policy,
    episode e reset with seed + e (the evaluation's starts) and its waypoint jitter and
    random actions drawn from a generator seeded with seed + e too, so that an episode
    depends on its own seed only."""
    if task.domain != "maze2d" or task.maze is None:
        raise ValueError(f"{task.name}: reference policies exist for the maze2d tasks only")
    if policy not in REFERENCE_POLICIES:
        raise ValueError(f"unknown reference policy {policy!r}; use expert or random")
    layout = MAZE_LAYOUTS[task.maze]
    rewards = np.zeros((episodes, task.episode_length))
    for e in range(episodes):
        rng = np.random.default_rng(seed + e)
        env = task.make_env()
        obs, _ = env.reset(seed=seed + e)
        controller = WaypointController(layout, rng)
        controller.set_target(obs[:2], layout.goal_cell)
        for step in range(task.episode_length):
            if policy == "expert":
                action, _ = controller.action(obs[:2], obs[2:])
            else:
                action = rng.uniform(env.action_space.low, env.action_space.high)
            obs, reward, _, _, _ = env.step(action)
            rewards[e, step] = reward
        env.close()
    return rewards


def reference_summary(task: TaskSpec, policy: str, episodes: int, seed: int = 0) -> ScoreSummary:
    """One reference policy's scores over `episodes` evaluation episodes."""
    rewards = reference_rewards(task, policy, episodes, seed)
    return summarize(task, rewards, (rewards > 0).any(axis=1))


def reference_returns(task: TaskSpec, episodes: int, seed: int = 0) -> dict[str, ScoreSummary]:
    """{"expert": ..., "random": ...} over `episodes` evaluation episodes each."""
    return {
        policy: reference_summary(task, policy, episodes, seed) for policy in REFERENCE_POLICIES
    }
