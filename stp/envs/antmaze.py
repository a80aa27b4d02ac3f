"""D4RL's AntMaze (antmaze-v2): D4RL's ant among D4RL's maze blocks, in D4RL's frame.

The environment D4RL's antmaze files were recorded in, and where the antmaze-* tasks are
evaluated (d4rl/locomotion/maze_env.py, ant.py, goal_reaching_env.py):
- one 4 x 4 x 2 m box per wall cell (i, j), centred at (4j - 4, 4i - 4, 1), so the start
  cell (1, 1) is the origin and y grows with the row;
- D4RL's ant (envs/d4rl_ant.py), observed as qpos[:15] + qvel[:14], reset with
  qpos + U(-0.1, 0.1) and qvel + 0.1 N(0, 1);
- a goal redrawn at every reset: the goal cell's centre + U(0, 1) + U(0, 0.5) per axis;
- reward 1 within 0.5 of the goal after the step; with `terminate_on_success`
  (evaluation) the episode then ends; the ant's own "unhealthy" end is not used.
Collection (`reset_cell` given) starts at that cell's centre + U(0, 1) per axis, as
D4RL's `non_zero_reset`. Random draws come from the environment's seeded generator,
where D4RL used numpy's global one, so episodes repeat for a seed.
gymnasium-robotics' AntMaze, which Minari's antmaze datasets were recorded in, is
`stp.envs.gym_antmaze`.
"""

from __future__ import annotations

import hashlib
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium_robotics.envs.maze import maps

from stp.atomic import atomic_write
from stp.envs.d4rl_ant import ANT_XML, OBS_DIM, make_d4rl_ant
from stp.envs.maze import MazeLayout

ANT_CELL_SIZE = 4.0  # maze_size_scaling of D4RL's AntMaze (and gymnasium-robotics')
WALL_HEIGHT = 2.0  # D4RL's maze_height 0.5 x maze_size_scaling 4
# The torso's distance at which a plan counts as touching a wall: the legs reach about
# 0.5 beyond the torso's centre when the ant stands.
ANT_AGENT_RADIUS = 0.5
D4RL_GOAL_RADIUS = 0.5
D4RL_RESET_CELL = (1, 1)
VELOCITY_DIMS = tuple(range(15, 29))  # qvel[:14] within the 29-dim observation

# The goal cells D4RL's "play" datasets were collected towards (the G cells of
# d4rl/locomotion/maze_env.py BIG_MAZE and HARDEST_MAZE), in (row, col).
PLAY_GOAL_CELLS: dict[str, tuple[tuple[int, int], ...]] = {
    "medium": ((2, 6), (5, 1), (6, 5)),
    "large": ((1, 6), (3, 5), (3, 10), (5, 2), (7, 4), (7, 6), (7, 9)),
}
# D4RL's evaluation goal cells (BIG_MAZE_TEST, HARDEST_MAZE_TEST).
EVALUATION_GOAL_CELLS = {"medium": (6, 6), "large": (7, 9)}


def _wall_map(grid: list[list]) -> tuple[tuple[int, ...], ...]:
    return tuple(tuple(1 if c == 1 else 0 for c in row) for row in grid)


# gymnasium-robotics' MEDIUM_MAZE / LARGE_MAZE are D4RL's BIG_MAZE / HARDEST_MAZE cell for cell.
ANTMAZE_LAYOUTS: dict[str, MazeLayout] = {
    maze: MazeLayout(
        maze, _wall_map(grid), EVALUATION_GOAL_CELLS[maze], ANT_CELL_SIZE, ANT_AGENT_RADIUS,
        origin_cell=D4RL_RESET_CELL,
    )
    for maze, grid in (("medium", maps.MEDIUM_MAZE), ("large", maps.LARGE_MAZE))
}  # fmt: skip


def d4rl_goal_noise(rng: np.random.Generator, layout: MazeLayout) -> np.ndarray:
    """D4RL's goal sampler noise, U(0, 1) + U(0, 0.5) per axis towards D4RL's +x, +y
    (in gymnasium-robotics' mirrored frame, its -y)."""
    return (rng.uniform(0.0, 1.0, 2) + rng.uniform(0.0, 0.5, 2)) * layout.row_axis


def d4rl_start_noise(rng: np.random.Generator, layout: MazeLayout) -> np.ndarray:
    """D4RL's noise on a collection start cell (`non_zero_reset`): U(0, 1) per axis."""
    return rng.uniform(0.0, 1.0, 2) * layout.row_axis


def mean_goal_xy(layout: MazeLayout) -> np.ndarray:
    """The evaluation goal's expected position: its cell centre plus the mean noise."""
    return layout.goal_xy + 0.75 * layout.row_axis


def maze_xml(layout: MazeLayout) -> Path:
    """D4RL's ant XML with `layout`'s wall blocks, written once into the temp directory
    (MuJoCo and Ant-v5 load models from files)."""
    tree = ET.parse(ANT_XML)
    worldbody = tree.find("worldbody")
    assert worldbody is not None
    half = ANT_CELL_SIZE / 2
    for row, col in np.argwhere(layout.walls):
        x, y = layout.cell_center(np.array((row, col)))
        ET.SubElement(
            worldbody,
            "geom",
            name=f"block_{row}_{col}",
            type="box",
            pos=f"{x:g} {y:g} {WALL_HEIGHT / 2:g}",
            size=f"{half:g} {half:g} {WALL_HEIGHT / 2:g}",
            contype="1",
            conaffinity="1",
            rgba="0.7 0.5 0.3 1.0",
        )
    text = ET.tostring(tree.getroot(), encoding="unicode")
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"stp-d4rl-antmaze-{layout.name}-{digest}.xml"
    if not path.is_file():
        atomic_write(path, lambda tmp: Path(tmp).write_text(text))
    return path


class AntMazeEnv(gym.Env):
    """D4RL antmaze-v2: D4RL's ant, maze, start, goal noise, reward and end (module doc).

    reset() starts at cell (1, 1) with the goal drawn at the evaluation cell; the options
    `reset_cell` and `goal_cell` choose others (data collection). info carries the goal.
    """

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(self, layout: MazeLayout, terminate_on_success: bool = True):
        if layout.origin_cell is None:
            raise ValueError(f"{layout.name}: D4RL's AntMaze needs a layout in D4RL's frame")
        self.layout = layout
        self.terminate_on_success = terminate_on_success
        self.ant = make_d4rl_ant(maze_xml(layout), terminate_when_unhealthy=False)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)
        self.action_space = self.ant.action_space
        self.goal = mean_goal_xy(layout)

    @property
    def model(self) -> mujoco.MjModel:
        """MuJoCo's model of the ant in its maze (rendering reads it)."""
        return self.ant.unwrapped.model  # type: ignore[attr-defined]

    @property
    def data(self) -> mujoco.MjData:
        """MuJoCo's state (qpos, qvel) of the ant."""
        return self.ant.unwrapped.data  # type: ignore[attr-defined]

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        self.ant.unwrapped.set_state(qpos, qvel)  # type: ignore[attr-defined]

    def _observation(self) -> np.ndarray:
        return np.concatenate([self.data.qpos[:15], self.data.qvel[:14]]).astype(np.float64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        # Ant-v5's reset is D4RL's: qpos + U(-0.1, 0.1) on all 15, qvel + 0.1 N(0, 1).
        self.ant.reset(seed=int(self.np_random.integers(2**31)))
        rng = self.np_random
        goal_cell = np.array(options.get("goal_cell", self.layout.goal_cell))
        goal = self.layout.cell_center(goal_cell) + d4rl_goal_noise(rng, self.layout)
        self.goal = np.maximum(goal, 0.0)  # D4RL's max(., 0); a no-op on free cells
        reset_cell = options.get("reset_cell")
        if reset_cell is not None:
            start = self.layout.cell_center(np.array(reset_cell))
            start = np.maximum(start + d4rl_start_noise(rng, self.layout), 0.0)
            qpos, qvel = self.data.qpos.copy(), self.data.qvel.copy()
            qpos[:2] = start  # D4RL replaces x, y (their U(-0.1, 0.1) jitter with it)
            self.set_state(qpos, qvel)
        return self._observation(), {"goal": self.goal.copy()}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.ant.step(action)
        obs = self._observation()
        success = bool(np.linalg.norm(obs[:2] - self.goal) <= D4RL_GOAL_RADIUS)
        info = {"success": success, "goal": self.goal.copy()}
        return obs, float(success), success and self.terminate_on_success, False, info

    def close(self) -> None:
        self.ant.close()


def make_antmaze_env(maze: str, episode_length: int, terminate_on_success: bool = True) -> gym.Env:
    """D4RL's AntMaze evaluation environment for `maze` ("medium" or "large")."""
    env = AntMazeEnv(ANTMAZE_LAYOUTS[maze], terminate_on_success)
    return gym.wrappers.TimeLimit(env, max_episode_steps=episode_length)
