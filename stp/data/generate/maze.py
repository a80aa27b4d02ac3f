"""Maze2D data collected the way D4RL collected it.

D4RL's `generate_maze2d_datasets.py`: a waypoint controller plans a grid path to a
random goal cell (Q-iteration on the maze grid), jitters the waypoints, tracks them with
a PD controller (p = 10, d = -1), adds N(0, 0.5^2) noise to each action and clips it;
on arrival (or after an episode length without one) it picks a new random goal cell.
The stream never resets. Rewards are relabelled against the fixed evaluation goal:
r_i = 1 when s_i is within 0.5 of it. `timeouts` marks the arrivals.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from tqdm import tqdm

from stp.envs.maze import D4RL_GOAL_RADIUS, Maze2DEnv, MazeLayout

P_GAIN = 10.0
D_GAIN = -1.0
ACTION_NOISE = 0.5
SOLVE_THRESHOLD = 0.1  # D4RL's controller: a waypoint counts as reached within 0.1
WAYPOINT_JITTER = 0.1  # each intermediate waypoint moves by U(-0.1, 0.1) per axis


def grid_distances(layout: MazeLayout, goal_cell: tuple[int, int]) -> np.ndarray:
    """Shortest-path steps from every free cell to `goal_cell` (4-connected; inf in walls).

    The fixed point of D4RL's Q-iteration on the grid: its greedy path is a shortest one.
    """
    dist = np.full(layout.walls.shape, np.inf)
    dist[goal_cell] = 0
    queue = deque([goal_cell])
    while queue:
        row, col = queue.popleft()
        for d_row, d_col in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nxt = (row + d_row, col + d_col)
            if (
                0 <= nxt[0] < layout.rows
                and 0 <= nxt[1] < layout.cols
                and not layout.walls[nxt]
                and dist[nxt] == np.inf
            ):
                dist[nxt] = dist[row, col] + 1
                queue.append(nxt)
    return dist


class WaypointController:
    """D4RL's waypoint PD controller, in PointMaze's frame."""

    def __init__(self, layout: MazeLayout, rng: np.random.Generator):
        self.layout = layout
        self.rng = rng
        self._distances = {
            tuple(cell): grid_distances(layout, tuple(cell)) for cell in layout.free_cells()
        }
        self.waypoints: list[np.ndarray] = []
        self.target_xy = np.zeros(2)

    def set_target(self, position: np.ndarray, target_cell: tuple[int, int]) -> None:
        """Plan the grid path from `position`'s cell to `target_cell` and jitter it."""
        dist = self._distances[target_cell]
        cell = tuple(self.layout.xy_to_cell(position))
        path: list[tuple[int, int]] = []
        while dist[cell] > 0:
            neighbours = [
                (cell[0] + dr, cell[1] + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))
            ]
            cell = min(neighbours, key=lambda c: dist[c] if self._inside(c) else np.inf)
            path.append(cell)
        self.target_xy = self.layout.cell_center(np.array(target_cell))
        self.waypoints = [
            self.layout.cell_center(np.array(c))
            + self.rng.uniform(-WAYPOINT_JITTER, WAYPOINT_JITTER, size=2)
            for c in path[:-1]
        ] + [self.target_xy]

    def _inside(self, cell: tuple[int, int]) -> bool:
        return 0 <= cell[0] < self.layout.rows and 0 <= cell[1] < self.layout.cols

    def action(self, position: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, bool]:
        """Noise-free PD action towards the current waypoint, and whether the goal is reached."""
        if np.linalg.norm(position - self.target_xy) < SOLVE_THRESHOLD:
            return np.clip(P_GAIN * (self.target_xy - position) + D_GAIN * velocity, -1, 1), True
        waypoint = self.waypoints[0]
        if len(self.waypoints) > 1 and np.linalg.norm(position - waypoint) < SOLVE_THRESHOLD:
            self.waypoints.pop(0)
            waypoint = self.waypoints[0]
        return np.clip(P_GAIN * (waypoint - position) + D_GAIN * velocity, -1, 1), False


def generate_maze2d(
    layout: MazeLayout,
    num_steps: int,
    seed: int,
    max_path_steps: int,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """Collect `num_steps` transitions; returns D4RL-layout arrays (see module doc)."""
    rng = np.random.default_rng(seed)
    env = Maze2DEnv(layout)
    state, _ = env.reset(seed=seed)
    controller = WaypointController(layout, rng)
    free = layout.free_cells()

    def new_target(position: np.ndarray) -> None:
        controller.set_target(position, tuple(free[rng.integers(len(free))]))

    new_target(state[:2])
    data = {
        "observations": np.zeros((num_steps, 4), np.float32),
        "actions": np.zeros((num_steps, 2), np.float32),
        "rewards": np.zeros(num_steps, np.float32),
        "terminals": np.zeros(num_steps, bool),
        "timeouts": np.zeros(num_steps, bool),
        "infos/goal": np.zeros((num_steps, 2), np.float32),
        "infos/qpos": np.zeros((num_steps, 2), np.float32),
        "infos/qvel": np.zeros((num_steps, 2), np.float32),
    }
    low, high = env.action_space.low, env.action_space.high
    goal = layout.goal_xy
    path_steps = 0
    for i in tqdm(range(num_steps), desc=f"maze2d-{layout.name}", disable=not progress):
        action, arrived = controller.action(state[:2], state[2:])
        action = np.clip(action + rng.normal(0.0, ACTION_NOISE, size=2), low, high)
        path_steps += 1
        done = arrived or path_steps >= max_path_steps
        data["observations"][i] = state
        data["actions"][i] = action
        data["rewards"][i] = float(np.linalg.norm(state[:2] - goal) <= D4RL_GOAL_RADIUS)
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
