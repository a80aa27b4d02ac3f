"""gymnasium-robotics' AntMaze-v4, evaluated the way D4RL's antmaze-v2 is: where
Minari's `D4RL/antmaze/*-v1` datasets were recorded, and so where runs trained on them
are evaluated.

gymnasium-robotics' AntMaze draws random start and goal cells with +-1.0 noise, rewards
within 0.45 and returns dict observations; `GymAntMazeEnv` restores D4RL's protocol
(start cell (1, 1), goal at the evaluation cell plus D4RL's noise, end within 0.5 or
after 1000 steps) and observes D4RL's 29 dimensions. Its physics and frame stay
gymnasium-robotics': gymnasium's Ant-v4 (timestep 0.01 x frame skip 5, gear 150), the maze
centred and mirrored against D4RL's (y decreasing with the row). D4RL's own AntMaze is
`stp.envs.antmaze`.
"""

from __future__ import annotations

from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium_robotics.envs.maze.ant_maze_v4 import AntMazeEnv as RoboticsAntMazeEnv

from stp.envs.antmaze import (
    ANT_AGENT_RADIUS,
    ANT_CELL_SIZE,
    ANTMAZE_LAYOUTS,
    D4RL_GOAL_RADIUS,
    D4RL_RESET_CELL,
    OBS_DIM,
    d4rl_goal_noise,
    d4rl_start_noise,
)
from stp.envs.maze import MazeLayout

# The same wall maps as D4RL's, in gymnasium-robotics' frame.
GYM_ANTMAZE_LAYOUTS: dict[str, MazeLayout] = {
    maze: MazeLayout(maze, d4rl.wall_map, d4rl.goal_cell, ANT_CELL_SIZE, ANT_AGENT_RADIUS)
    for maze, d4rl in ANTMAZE_LAYOUTS.items()
}


class GymAntMazeEnv(gym.Wrapper):
    """AntMaze with D4RL antmaze-v2's start, goal, goal radius and 29-dim observations.

    reset() starts at cell (1, 1) with the goal at the evaluation cell; the options
    `reset_cell` and `goal_cell` choose others (data collection), a chosen start cell
    getting D4RL's start noise. As in D4RL's ant, qpos gets U(-0.1, 0.1) and qvel
    N(0, 0.1^2) noise. Reward: 1.0 within 0.5 of the goal. With `terminate_on_success`
    (evaluation) the episode then ends; without it (collection) it goes on.
    """

    def __init__(self, layout: MazeLayout, terminate_on_success: bool = True):
        env = RoboticsAntMazeEnv(
            maze_map=[list(row) for row in layout.wall_map],
            continuing_task=True,
            reset_target=True,  # the goal stays where it is; this wrapper decides the end
        )
        env.position_noise_range = 0.0  # D4RL's noise is drawn here instead
        super().__init__(env)
        self.layout = layout
        self.terminate_on_success = terminate_on_success
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)
        self.goal = layout.goal_xy

    def _observation(self) -> np.ndarray:
        data = cast(RoboticsAntMazeEnv, self.env.unwrapped).data
        return np.concatenate([data.qpos[:15], data.qvel[:14]]).astype(np.float64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        options = options or {}
        goal_cell = tuple(options.get("goal_cell", self.layout.goal_cell))
        reset_cell = options.get("reset_cell")
        cells = {"goal_cell": np.array(goal_cell)}
        if reset_cell is not None:
            cells["reset_cell"] = np.array(reset_cell)
        else:
            cells["reset_cell"] = np.array(D4RL_RESET_CELL)
        self.env.reset(seed=seed, options=cells)
        maze_env = cast(RoboticsAntMazeEnv, self.env.unwrapped)
        rng = maze_env.np_random
        self.goal = self.layout.cell_center(np.array(goal_cell)) + d4rl_goal_noise(rng, self.layout)
        maze_env.goal = self.goal.copy()
        maze_env.update_target_site_pos()
        ant = maze_env.ant_env
        qpos = ant.init_qpos + rng.uniform(-0.1, 0.1, ant.model.nq)
        qvel = ant.init_qvel + rng.normal(0.0, 0.1, ant.model.nv)
        start = self.layout.cell_center(cells["reset_cell"])
        if reset_cell is not None:
            start = start + d4rl_start_noise(rng, self.layout)
        qpos[:2] = start + qpos[:2] - ant.init_qpos[:2]  # the U(-0.1, 0.1) jitter kept
        ant.set_state(qpos, qvel)
        return self._observation(), {"goal": self.goal.copy()}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        _, _, _, truncated, info = self.env.step(action)
        obs = self._observation()
        success = bool(np.linalg.norm(obs[:2] - self.goal) <= D4RL_GOAL_RADIUS)
        info = {**info, "success": success, "goal": self.goal.copy()}
        return obs, float(success), success and self.terminate_on_success, truncated, info


def make_gym_antmaze_env(
    maze: str, episode_length: int, terminate_on_success: bool = True
) -> gym.Env:
    """gymnasium-robotics' AntMaze for `maze` ("medium" or "large"), scored as D4RL's."""
    env = GymAntMazeEnv(GYM_ANTMAZE_LAYOUTS[maze], terminate_on_success)
    return gym.wrappers.TimeLimit(env, max_episode_steps=episode_length)
