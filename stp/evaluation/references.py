"""Returns of each domain's scripted expert and of a random policy, as score references.

D4RL normalises maze2d by a random policy (0) and its waypoint expert (100). Running
both here on our environment shows how far our scores can be compared with D4RL's. On
the kitchen, whose files here are scripted (`stp data generate kitchen-*`), the expert
is the collecting controller doing the four targets: the data's own ceiling.
"""

from __future__ import annotations

from collections.abc import Generator

import gymnasium as gym
import numpy as np

from stp.envs.rollout import action_bounds
from stp.evaluation.scores import ScoreSummary, summarize
from stp.tasks import TaskSpec

REFERENCE_POLICIES = ("expert", "random")


def reference_rewards(task: TaskSpec, policy: str, episodes: int, seed: int = 0) -> np.ndarray:
    """(episodes, T) per-step rewards of the scripted expert or a uniform random policy,
    zero after an episode's end.

    Episode e is reset with seed + e (the evaluation's starts), and its expert's random
    choices (waypoint jitter; the kitchen's subtask order, variations and noise) or its
    random actions come from a generator seeded with seed + e too, so that an episode
    depends on its own seed only. Maze2D's expert is the waypoint controller that
    collected the data; the kitchen's is the scripted controller doing the four targets
    in a random order, with the data's action noise.
    """
    if policy not in REFERENCE_POLICIES:
        raise ValueError(f"unknown reference policy {policy!r}; use expert or random")
    if not ((task.domain == "maze2d" and task.maze is not None) or task.domain == "kitchen"):
        raise ValueError(f"{task.name}: reference policies exist for the maze2d and kitchen tasks")
    rewards = np.zeros((episodes, task.episode_length))
    for e in range(episodes):
        rng = np.random.default_rng(seed + e)
        env = task.make_env()
        obs, _ = env.reset(seed=seed + e)
        if policy == "random":
            actions = _random_actions(env, rng)
        elif task.domain == "kitchen":
            actions = _kitchen_expert_actions(env, task, rng)
        else:
            actions = _maze_expert_actions(task, obs, rng)
        action = next(actions)
        for step in range(task.episode_length):
            obs, reward, terminated, truncated, _ = env.step(action)
            rewards[e, step] = reward
            if terminated or truncated:
                break
            action = actions.send(obs)
        env.close()
    return rewards


# Each policy is a generator that is sent the observation after each step.
Actions = Generator[np.ndarray, np.ndarray, None]


def _random_actions(env: gym.Env, rng: np.random.Generator) -> Actions:
    low, high = action_bounds(env)
    while True:
        yield rng.uniform(low, high)


def _maze_expert_actions(task: TaskSpec, obs: np.ndarray, rng: np.random.Generator) -> Actions:
    from stp.envs.maze import MAZE_LAYOUTS
    from stp.envs.maze_controller import WaypointController

    assert task.maze is not None, task.name
    layout = MAZE_LAYOUTS[task.maze]
    controller = WaypointController(layout, rng)
    controller.set_target(obs[:2], layout.goal_cell)
    while True:
        action, _ = controller.action(obs[:2], obs[2:])
        obs = yield action


def _kitchen_expert_actions(env: gym.Env, task: TaskSpec, rng: np.random.Generator) -> Actions:
    from stp.data.generate.kitchen import KitchenCollection, ordered_plan, scripted_actions
    from stp.data.kitchen import kitchen_targets

    plan = ordered_plan(kitchen_targets(task), rng)
    yield from scripted_actions(env.unwrapped, plan, rng, KitchenCollection())
    while True:  # every script has finished: hold still for the rest of the episode
        yield np.zeros(gym.spaces.flatdim(env.action_space))


def reference_summary(task: TaskSpec, policy: str, episodes: int, seed: int = 0) -> ScoreSummary:
    """One reference policy's scores over `episodes` evaluation episodes."""
    rewards = reference_rewards(task, policy, episodes, seed)
    return summarize(task, rewards, np.asarray((rewards > 0).any(axis=1)))


def reference_returns(task: TaskSpec, episodes: int, seed: int = 0) -> dict[str, ScoreSummary]:
    """{"expert": ..., "random": ...} over `episodes` evaluation episodes each."""
    return {
        policy: reference_summary(task, policy, episodes, seed) for policy in REFERENCE_POLICIES
    }
