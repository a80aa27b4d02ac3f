"""Maze2D data collected the way D4RL collected it.

D4RL's `generate_maze2d_datasets.py`: a waypoint controller plans a grid path to a
random goal cell (Q-iteration on the maze grid), jitters the waypoints, tracks them with
a PD controller (p = 10, d = -1), adds N(0, 0.5^2) noise to each action and clips it;
on arrival (or after an episode length without one) it picks a new random goal cell.
The stream never resets. Rewards are relabelled against the fixed evaluation goal:
r_i = 1 when s_i is within 0.5 of it. `timeouts` marks the arrivals.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from stp.envs.maze import Maze2DEnv, MazeLayout, goal_reward
from stp.envs.maze_controller import WaypointController
from stp.envs.rollout import action_bounds

ACTION_NOISE = 0.5  # D4RL: N(0, 0.5^2) added to every action, then clipped


def generate_maze2d(
    layout: MazeLayout,
    num_transitions: int,
    seed: int,
    max_path_steps: int,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """Collect `num_transitions` transitions; returns D4RL-layout arrays (see module doc)."""
    rng = np.random.default_rng(seed)
    env = Maze2DEnv(layout)
    state, _ = env.reset(seed=seed)
    controller = WaypointController(layout, rng)
    free = layout.free_cells()

    def new_target(position: np.ndarray) -> None:
        controller.set_target(position, tuple(free[rng.integers(len(free))]))

    new_target(state[:2])
    data = {
        "observations": np.zeros((num_transitions, 4), np.float32),
        "actions": np.zeros((num_transitions, 2), np.float32),
        "rewards": np.zeros(num_transitions, np.float32),
        "terminals": np.zeros(num_transitions, bool),
        "timeouts": np.zeros(num_transitions, bool),
        "infos/goal": np.zeros((num_transitions, 2), np.float32),
        "infos/qpos": np.zeros((num_transitions, 2), np.float32),
        "infos/qvel": np.zeros((num_transitions, 2), np.float32),
    }
    low, high = action_bounds(env)
    path_steps = 0
    for i in tqdm(range(num_transitions), desc=f"maze2d-{layout.name}", disable=not progress):
        action, arrived = controller.action(state[:2], state[2:])
        action = np.clip(action + rng.normal(0.0, ACTION_NOISE, size=2), low, high)
        path_steps += 1
        done = arrived or path_steps >= max_path_steps
        data["observations"][i] = state
        data["actions"][i] = action
        data["rewards"][i] = goal_reward(layout, state[:2])
        data["timeouts"][i] = done
        data["infos/goal"][i] = controller.target_xy
        data["infos/qpos"][i] = state[:2]
        data["infos/qvel"][i] = state[2:]
        state, *_ = env.step(action)
        if done:
            new_target(state[:2])
            path_steps = 0
    env.close()
    return data
