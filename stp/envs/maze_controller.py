"""D4RL's waypoint controller for Maze2D, in PointMaze's frame.

D4RL's `generate_maze2d_datasets.py` plans a grid path to a goal cell (Q-iteration on
the maze grid), jitters the waypoints and tracks them with a PD controller (p = 10,
d = -1). Data generation adds action noise to it; `stp data reference` runs it noise-free
as the expert whose return D4RL's normalisation calls 100.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from stp.envs.maze import MazeLayout

P_GAIN = 10.0
D_GAIN = -1.0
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
