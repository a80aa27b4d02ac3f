"""Maze2D on gymnasium-robotics PointMaze, made to score like D4RL's maze2d.

PointMaze's layouts and point-mass dynamics equal D4RL's, but it draws a random goal
each reset, rewards within 0.45 of the goal and returns dict observations. D4RL's
maze2d fixes one evaluation goal cell, rewards within 0.5 of it, never terminates and
observes (x, y, vx, vy). `Maze2DEnv` restores D4RL's behaviour; `MazeLayout` gives the
wall map in PointMaze's frame, used by data generation, the feasibility penalty
(`stp/planning/feasibility.py`) and plots.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal, cast

import gymnasium as gym
import numpy as np
from gymnasium_robotics.envs.maze import maps
from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv

# D4RL's goal radius for maze2d (PointMaze itself uses 0.45).
D4RL_GOAL_RADIUS = 0.5
# D4RL's maze2d reset (d4rl/pointmaze/maze_model.py, `reset_model`): the start position is
# a free cell's centre (the goal cell included) plus U(-0.1, 0.1) per axis, and the start
# velocity is 0.1 N(0, 1) per axis.
D4RL_START_NOISE = 0.1
D4RL_START_VELOCITY_STD = 0.1
# Written into every Maze2D evaluation, so results under another start rule are told apart.
MAZE2D_STARTS = "d4rl"
# The point mass is a sphere of radius 0.1 (gymnasium-robotics assets/point/point.xml).
AGENT_RADIUS = 0.1


@dataclass(frozen=True)
class MazeLayout:
    """A maze's wall map (1 = wall) and D4RL evaluation goal cell, in its environment's frame.

    gymnasium-robotics' frame (`origin_cell` None): cell (row, col) has its centre at
    x = (col + 0.5 - W/2) s, y = (H/2 - 0.5 - row) s for cells of size s (1 in PointMaze,
    4 in AntMaze), exactly as `gymnasium_robotics.envs.maze.maze_v4.Maze.cell_rowcol_to_xy`.
    D4RL's AntMaze frame (`origin_cell` set): x = (col - c0) s, y = (row - r0) s, the
    origin at the centre of cell (r0, c0), y growing with the row (d4rl/locomotion/maze_env.py).
    """

    name: str
    wall_map: tuple[tuple[int, ...], ...]
    goal_cell: tuple[int, int]
    cell_size: float = 1.0  # side of one cell (maze_size_scaling)
    agent_radius: float = AGENT_RADIUS  # the feasibility check's disc around the agent's xy
    origin_cell: tuple[int, int] | None = None  # D4RL's frame: the cell centred at (0, 0)

    @cached_property
    def walls(self) -> np.ndarray:
        """(rows, cols) bool array, True where a wall is."""
        return np.asarray(self.wall_map, dtype=bool)

    @property
    def rows(self) -> int:
        return self.walls.shape[0]

    @property
    def cols(self) -> int:
        return self.walls.shape[1]

    @property
    def row_axis(self) -> np.ndarray:
        """(2,) xy direction of a growing row and column: D4RL's "+x, +y" in this frame."""
        return np.array([1.0, 1.0 if self.origin_cell is not None else -1.0])

    def cell_center(self, cells: np.ndarray) -> np.ndarray:
        """(..., 2) integer (row, col) -> (..., 2) xy of the cell centres."""
        cells = np.asarray(cells, dtype=np.float64)
        if self.origin_cell is not None:
            x = cells[..., 1] - self.origin_cell[1]
            y = cells[..., 0] - self.origin_cell[0]
        else:
            x = cells[..., 1] + 0.5 - self.cols / 2
            y = self.rows / 2 - 0.5 - cells[..., 0]
        return np.stack([x, y], axis=-1) * self.cell_size

    def xy_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) xy -> (..., 2) integer (row, col); may fall outside the map."""
        xy = np.asarray(xy, dtype=np.float64) / self.cell_size
        if self.origin_cell is not None:
            row = np.floor(xy[..., 1] + self.origin_cell[0] + 0.5).astype(np.int64)
            col = np.floor(xy[..., 0] + self.origin_cell[1] + 0.5).astype(np.int64)
        else:
            row = np.floor(self.rows / 2 - xy[..., 1]).astype(np.int64)
            col = np.floor(xy[..., 0] + self.cols / 2).astype(np.int64)
        return np.stack([row, col], axis=-1)

    def in_wall(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) xy -> (...) bool: inside a wall cell or outside the map."""
        cells = self.xy_to_cell(xy)
        row, col = cells[..., 0], cells[..., 1]
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        wall = np.ones(row.shape, dtype=bool)
        wall[inside] = self.walls[row[inside], col[inside]]
        return wall

    def free_cells(self) -> np.ndarray:
        """(n_free, 2) integer (row, col) of every free cell, row-major order."""
        return np.argwhere(~self.walls)

    @property
    def goal_xy(self) -> np.ndarray:
        return self.cell_center(np.array(self.goal_cell))

    def extent(self) -> tuple[float, float, float, float]:
        """(left, right, bottom, top) of the whole map in xy, for plotting."""
        # The centres of cell (0, 0) and of the cell past the last corner, moved half a
        # cell back onto the map's edge.
        first, past = self.cell_center(np.array([(0, 0), (self.rows, self.cols)]))
        half = self.cell_size / 2 * self.row_axis
        (left, first_y), (right, past_y) = first - half, past - half
        return (left, right, min(first_y, past_y), max(first_y, past_y))

    @property
    def image_origin(self) -> Literal["lower", "upper"]:
        """matplotlib's `origin` that draws the wall map's row 0 where its cells lie."""
        return "lower" if self.origin_cell is not None else "upper"


def _layout(name: str, wall_map: list[list[int]], goal_cell: tuple[int, int]) -> MazeLayout:
    return MazeLayout(name, tuple(tuple(int(c) for c in row) for row in wall_map), goal_cell)


# D4RL's evaluation goal cells: U-Maze (1,1), Medium (6,6), Large (7,9), in (row, col).
MAZE_LAYOUTS: dict[str, MazeLayout] = {
    "umaze": _layout("umaze", maps.U_MAZE, (1, 1)),
    "medium": _layout("medium", maps.MEDIUM_MAZE, (6, 6)),
    "large": _layout("large", maps.LARGE_MAZE, (7, 9)),
}


def goal_reward(layout: MazeLayout, xy: np.ndarray) -> np.ndarray:
    """D4RL maze2d's sparse reward: 1.0 within 0.5 of the goal cell's centre. (..., 2) -> (...)."""
    distance = np.linalg.norm(np.asarray(xy) - layout.goal_xy, axis=-1)
    return (distance <= D4RL_GOAL_RADIUS).astype(np.float64)


def d4rl_start(layout: MazeLayout, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(qpos, qvel) of a start drawn as D4RL's maze2d `reset_model` draws it."""
    free = layout.free_cells()
    cell = free[rng.integers(len(free))]
    qpos = layout.cell_center(cell) + rng.uniform(-D4RL_START_NOISE, D4RL_START_NOISE, 2)
    qvel = D4RL_START_VELOCITY_STD * rng.standard_normal(2)
    return qpos, qvel


class Maze2DEnv(gym.Wrapper):
    """PointMaze with D4RL maze2d's fixed goal, 0.5 goal radius and flat observations.

    Observation: (x, y, vx, vy). Reward: 1.0 when the new position is within 0.5 of the
    goal cell's centre, else 0.0. Never terminates; `gym.wrappers.TimeLimit` truncates.
    Reset as D4RL's: the start cell uniform over all free cells, the goal's included
    (PointMaze never starts near the goal), plus D4RL's position and velocity noise, all
    drawn from the generator that `reset(seed=...)` seeds.
    """

    def __init__(self, layout: MazeLayout):
        env = PointMazeEnv(
            maze_map=[list(row) for row in layout.wall_map],
            continuing_task=True,
            reset_target=False,
        )
        super().__init__(env)
        self.layout = layout
        self.observation_space = env.observation_space["observation"]
        self._goal = layout.goal_xy

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        options = {"goal_cell": np.array(self.layout.goal_cell), **(options or {})}
        _, info = self.env.reset(seed=seed, options=options)
        maze_env = cast(PointMazeEnv, self.env.unwrapped)
        maze_env.goal = self._goal.copy()  # D4RL's goal sits at the cell centre, no noise
        maze_env.update_target_site_pos()
        qpos, qvel = d4rl_start(self.layout, maze_env.np_random)
        maze_env.point_env.set_state(qpos, qvel)
        info["goal"] = self._goal.copy()
        info["success"] = bool(goal_reward(self.layout, qpos))
        return np.concatenate([qpos, qvel]), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, _, _, truncated, info = self.env.step(action)
        state = obs["observation"].astype(np.float64)
        reward = float(goal_reward(self.layout, state[:2]))
        info["success"] = reward > 0
        return state, reward, False, truncated, info


def make_maze2d_env(layout_name: str, episode_length: int) -> gym.Env:
    """Maze2D evaluation environment for `layout_name`, truncated at `episode_length`."""
    env = Maze2DEnv(MAZE_LAYOUTS[layout_name])
    return gym.wrappers.TimeLimit(env, max_episode_steps=episode_length)
