"""MazeLayout's frame against PointMaze's own, and Maze2DEnv."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv

from stp.envs.maze import (
    D4RL_GOAL_RADIUS,
    D4RL_START_NOISE,
    D4RL_START_VELOCITY_STD,
    MAZE_LAYOUTS,
    MazeLayout,
)
from stp.tasks import get_task

LAYOUTS = sorted(MAZE_LAYOUTS)


def _all_cells(layout: MazeLayout) -> np.ndarray:
    rows, cols = np.meshgrid(np.arange(layout.rows), np.arange(layout.cols), indexing="ij")
    return np.stack([rows.ravel(), cols.ravel()], axis=-1)


@pytest.mark.parametrize("name", LAYOUTS)
def test_cell_center_matches_pointmaze(name: str) -> None:
    layout = MAZE_LAYOUTS[name]
    env = PointMazeEnv(maze_map=[list(row) for row in layout.wall_map])
    try:
        maze = env.unwrapped.maze
        assert (maze.map_length, maze.map_width) == (layout.rows, layout.cols)
        for cell in _all_cells(layout):
            expected = maze.cell_rowcol_to_xy(cell)
            np.testing.assert_allclose(layout.cell_center(cell), expected, atol=1e-12)
        # Batched form agrees with the per-cell one.
        cells = _all_cells(layout)
        batched = layout.cell_center(cells)
        assert batched.shape == (len(cells), 2)
        for cell, xy in zip(cells, batched, strict=True):
            np.testing.assert_allclose(xy, maze.cell_rowcol_to_xy(cell), atol=1e-12)
    finally:
        env.close()


@pytest.mark.parametrize("name", LAYOUTS)
def test_xy_to_cell_inverts_cell_center(name: str) -> None:
    layout = MAZE_LAYOUTS[name]
    cells = _all_cells(layout)
    centres = layout.cell_center(cells)
    np.testing.assert_array_equal(layout.xy_to_cell(centres), cells)
    # Anywhere strictly inside a cell maps back to it.
    for offset in ([0.49, 0.49], [-0.49, -0.49], [0.49, -0.49], [-0.3, 0.2]):
        np.testing.assert_array_equal(layout.xy_to_cell(centres + np.array(offset)), cells)


@pytest.mark.parametrize("name", LAYOUTS)
def test_in_wall_at_centres_and_outside(name: str) -> None:
    layout = MAZE_LAYOUTS[name]
    cells = _all_cells(layout)
    centres = layout.cell_center(cells)
    expected = layout.walls[cells[:, 0], cells[:, 1]]
    np.testing.assert_array_equal(layout.in_wall(centres), expected)
    assert expected.any() and (~expected).any()
    left, right, bottom, top = layout.extent()
    outside = np.array([[left - 0.5, 0.0], [right + 0.5, 0.0], [0.0, bottom - 0.5], [0.0, top + 3]])
    assert layout.in_wall(outside).all()
    # A single point (no batch dimension) works too.
    free = layout.cell_center(layout.free_cells()[0])
    assert not bool(layout.in_wall(free))
    assert bool(layout.in_wall(np.array([right + 1.0, top + 1.0])))


def test_goal_cells_are_free() -> None:
    for layout in MAZE_LAYOUTS.values():
        assert not layout.walls[layout.goal_cell]
    assert MAZE_LAYOUTS["umaze"].goal_cell == (1, 1)
    assert MAZE_LAYOUTS["medium"].goal_cell == (6, 6)
    assert MAZE_LAYOUTS["large"].goal_cell == (7, 9)


# U-Maze (5 x 5):   row 1 = 1 0 0 0 1,  row 2 = 1 1 1 0 1,  row 3 = 1 0 0 0 1
UMAZE = MAZE_LAYOUTS["umaze"]


@pytest.fixture
def umaze_env():
    env = get_task("maze2d-umaze").make_env()
    yield env
    env.close()


def _teleport(env, xy) -> None:
    point_env = env.unwrapped.point_env
    qpos = np.asarray(xy, dtype=np.float64)
    point_env.set_state(qpos, np.zeros_like(qpos))


def test_maze2d_goal_fixed_across_resets(umaze_env) -> None:
    goal = UMAZE.cell_center(np.array([1, 1]))
    np.testing.assert_allclose(
        goal, umaze_env.unwrapped.maze.cell_rowcol_to_xy(np.array([1, 1])), atol=1e-12
    )
    starts = []
    for seed in (0, 1, 2, 3, 17):
        obs, info = umaze_env.reset(seed=seed)
        assert obs.shape == (4,) and obs.dtype == np.float64
        assert umaze_env.observation_space.shape == (4,)
        np.testing.assert_array_equal(info["goal"], goal)
        np.testing.assert_array_equal(umaze_env.unwrapped.goal, goal)
        assert not UMAZE.in_wall(obs[:2])
        starts.append(obs[:2])
        obs, *_ = umaze_env.step(np.zeros(2))
        assert obs.shape == (4,)
        np.testing.assert_array_equal(umaze_env.unwrapped.goal, goal)
    # Different seeds start in different places (random free cell plus jitter).
    assert len({tuple(np.round(s, 6)) for s in starts}) > 1


@pytest.mark.parametrize("task", ["maze2d-umaze", "maze2d-medium"])
def test_maze2d_starts_follow_d4rl_reset(task: str) -> None:
    """D4RL's reset_model: any free cell, the goal's included, U(-0.1, 0.1) position
    jitter, 0.1 N(0, 1) velocity."""
    env = get_task(task).make_env()
    layout = env.get_wrapper_attr("layout")
    free = [tuple(c) for c in layout.free_cells()]
    n = 300 * len(free)
    cells, offsets, velocities = [], [], []
    for seed in range(n):
        obs, _ = env.reset(seed=seed)
        cell = tuple(layout.xy_to_cell(obs[:2]))
        cells.append(cell)
        offsets.append(obs[:2] - layout.cell_center(np.array(cell)))
        velocities.append(obs[2:])
        np.testing.assert_array_equal(env.unwrapped.point_env.data.qvel, obs[2:])
    env.close()
    counts = {c: cells.count(c) for c in free}
    assert set(cells) == set(free)  # every free cell, and no wall cell
    p = 1 / len(free)
    tolerance = 4 * np.sqrt(p * (1 - p) / n)
    assert abs(counts[layout.goal_cell] / n - p) < tolerance
    assert all(abs(k / n - p) < tolerance for k in counts.values()), counts
    offsets, velocities = np.array(offsets), np.array(velocities)
    assert np.abs(offsets).max() <= D4RL_START_NOISE
    np.testing.assert_allclose(offsets.std(axis=0), D4RL_START_NOISE / np.sqrt(3), rtol=0.05)
    np.testing.assert_allclose(velocities.mean(axis=0), 0.0, atol=0.01)
    np.testing.assert_allclose(velocities.std(axis=0), D4RL_START_VELOCITY_STD, rtol=0.05)


def test_maze2d_reset_repeats_with_its_seed(umaze_env) -> None:
    first, _ = umaze_env.reset(seed=5)
    umaze_env.step(np.ones(2))
    again, _ = umaze_env.reset(seed=5)
    np.testing.assert_array_equal(first, again)
    other, _ = umaze_env.reset(seed=6)
    assert not np.array_equal(first, other)


@pytest.mark.parametrize(
    ("distance", "expected"),
    [(0.0, 1.0), (0.3, 1.0), (D4RL_GOAL_RADIUS - 0.01, 1.0), (D4RL_GOAL_RADIUS + 0.01, 0.0)],
)
def test_maze2d_reward_within_goal_radius(umaze_env, distance: float, expected: float) -> None:
    umaze_env.reset(seed=0)
    goal = UMAZE.goal_xy
    target = goal + np.array([distance, 0.0])  # towards cell (1, 2), still free
    _teleport(umaze_env, target)
    obs, reward, terminated, truncated, info = umaze_env.step(np.zeros(2))
    np.testing.assert_allclose(obs[:2], target, atol=1e-6)
    assert reward == expected
    assert bool(info["success"]) == (expected == 1.0)
    assert not terminated and not truncated


def test_maze2d_far_from_goal_gives_zero(umaze_env) -> None:
    umaze_env.reset(seed=0)
    _teleport(umaze_env, UMAZE.cell_center(np.array([3, 1])))
    _, reward, *_ = umaze_env.step(np.zeros(2))
    assert reward == 0.0


def test_maze2d_never_terminates_truncates_at_episode_length(umaze_env) -> None:
    assert get_task("maze2d-umaze").episode_length == 300
    umaze_env.reset(seed=0)
    _teleport(umaze_env, UMAZE.goal_xy)  # sit on the goal: PointMaze would end here
    rewards = []
    for t in range(1, 301):
        _, reward, terminated, truncated, _ = umaze_env.step(np.zeros(2))
        rewards.append(reward)
        assert not terminated
        assert truncated == (t == 300), t
    assert all(r == 1.0 for r in rewards)
