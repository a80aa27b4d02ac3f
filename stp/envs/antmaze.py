"""AntMaze on gymnasium-robotics' AntMaze-v4, evaluated the way D4RL's antmaze-v2 is.

D4RL's antmaze-v2 evaluation starts the ant at cell (1, 1), draws the goal per episode
at the evaluation cell ((6, 6) on medium, (7, 9) on large) plus D4RL's uniform goal
noise, ends the episode when the torso comes within 0.5 of the goal or after 1000
steps, and scores 100 x success. gymnasium-robotics' AntMaze draws random start and
goal cells with +-1.0 noise, rewards within 0.45 and returns dict observations;
`AntMazeEnv` restores D4RL's protocol and observes D4RL's 29 dimensions
(x, y, z, torso quaternion, 8 joint angles = qpos[:15], then qvel[:14]).

The frame and the physics stay gymnasium-robotics' (ant of gymnasium's Ant-v4: timestep
0.01 x frame skip 5, gear 150; y decreasing with the row), not D4RL's (timestep 0.02,
gear 30, y growing with the row): data are generated in this environment, and D4RL's
own antmaze files, recorded under the other physics, are refused by the loader.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium_robotics.envs.maze import maps
from gymnasium_robotics.envs.maze.ant_maze_v4 import AntMazeEnv as GymAntMazeEnv

from stp.envs.maze import MazeLayout

ANT_CELL_SIZE = 4.0  # maze_size_scaling of AntMaze (D4RL's too)
# The torso's distance at which a plan counts as touching a wall: the legs reach about
# 0.5 beyond the torso's centre when the ant stands.
ANT_AGENT_RADIUS = 0.5
D4RL_GOAL_RADIUS = 0.5
D4RL_RESET_CELL = (1, 1)
OBS_DIM = 29
VELOCITY_DIMS = tuple(range(15, 29))  # qvel[:14] within the 29-dim observation


def _layout(name: str, wall_map: list[list], goal_cell: tuple[int, int]) -> MazeLayout:
    walls = tuple(tuple(1 if c == 1 else 0 for c in row) for row in wall_map)
    return MazeLayout(name, walls, goal_cell, ANT_CELL_SIZE, ANT_AGENT_RADIUS)


# gymnasium-robotics' MEDIUM_MAZE / LARGE_MAZE are D4RL's BIG_MAZE / HARDEST_MAZE.
ANTMAZE_LAYOUTS: dict[str, MazeLayout] = {
    "medium": _layout("medium", maps.MEDIUM_MAZE, (6, 6)),
    "large": _layout("large", maps.LARGE_MAZE, (7, 9)),
}

# The goal cells D4RL's "play" datasets were collected towards (the G cells of
# d4rl/locomotion/maze_env.py BIG_MAZE and HARDEST_MAZE), in (row, col).
PLAY_GOAL_CELLS: dict[str, tuple[tuple[int, int], ...]] = {
    "medium": ((2, 6), (5, 1), (6, 5)),
    "large": ((1, 6), (3, 5), (3, 10), (5, 2), (7, 4), (7, 6), (7, 9)),
}


def d4rl_goal_noise(rng: np.random.Generator) -> np.ndarray:
    """D4RL's goal sampler noise, U(0, 1) + U(0, 0.5) per axis, mirrored into this frame.

    D4RL adds it towards +x and +y of its own frame, whose y is this frame's -y.
    """
    noise = rng.uniform(0.0, 1.0, 2) + rng.uniform(0.0, 0.5, 2)
    return noise * np.array([1.0, -1.0])


def d4rl_start_noise(rng: np.random.Generator) -> np.ndarray:
    """D4RL's noise on a non-default start cell (`non_zero_reset`): U(0, 1) per axis."""
    return rng.uniform(0.0, 1.0, 2) * np.array([1.0, -1.0])


def mean_goal_xy(layout: MazeLayout) -> np.ndarray:
    """The evaluation goal's expected position: its cell centre plus the mean noise."""
    return layout.goal_xy + np.array([0.75, -0.75])


class AntMazeEnv(gym.Wrapper):
    """AntMaze with D4RL antmaze-v2's start, goal, goal radius and 29-dim observations.

    reset() starts at cell (1, 1) with the goal at the evaluation cell; the options
    `reset_cell` and `goal_cell` choose others (data collection), a chosen start cell
    getting D4RL's start noise. As in D4RL's ant, qpos gets U(-0.1, 0.1) and qvel
    N(0, 0.1^2) noise. Reward: 1.0 within 0.5 of the goal. With `terminate_on_success`
    (evaluation) the episode then ends; without it (collection) it goes on.
    """

    def __init__(self, layout: MazeLayout, terminate_on_success: bool = True):
        env = GymAntMazeEnv(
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
        data = self.env.unwrapped.data
        return np.concatenate([data.qpos[:15], data.qvel[:14]]).astype(np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = options or {}
        goal_cell = tuple(options.get("goal_cell", self.layout.goal_cell))
        reset_cell = options.get("reset_cell")
        cells = {"goal_cell": np.array(goal_cell)}
        if reset_cell is not None:
            cells["reset_cell"] = np.array(reset_cell)
        else:
            cells["reset_cell"] = np.array(D4RL_RESET_CELL)
        self.env.reset(seed=seed, options=cells)
        maze_env = self.env.unwrapped
        rng = maze_env.np_random
        self.goal = self.layout.cell_center(np.array(goal_cell)) + d4rl_goal_noise(rng)
        maze_env.goal = self.goal.copy()
        maze_env.update_target_site_pos()
        ant = maze_env.ant_env
        qpos = ant.init_qpos + rng.uniform(-0.1, 0.1, ant.model.nq)
        qvel = ant.init_qvel + rng.normal(0.0, 0.1, ant.model.nv)
        start = self.layout.cell_center(cells["reset_cell"])
        if reset_cell is not None:
            start = start + d4rl_start_noise(rng)
        qpos[:2] = start + qpos[:2] - ant.init_qpos[:2]  # the U(-0.1, 0.1) jitter kept
        ant.set_state(qpos, qvel)
        return self._observation(), {"goal": self.goal.copy()}

    def step(self, action):
        _, _, _, truncated, info = self.env.step(action)
        obs = self._observation()
        success = bool(np.linalg.norm(obs[:2] - self.goal) <= D4RL_GOAL_RADIUS)
        info = {**info, "success": success, "goal": self.goal.copy()}
        return obs, float(success), success and self.terminate_on_success, truncated, info


def make_antmaze_env(maze: str, episode_length: int, terminate_on_success: bool = True) -> gym.Env:
    """AntMaze evaluation environment for `maze` ("medium" or "large")."""
    env = AntMazeEnv(ANTMAZE_LAYOUTS[maze], terminate_on_success)
    return gym.wrappers.TimeLimit(env, max_episode_steps=episode_length)
