"""D4RL-style maze2d data: determinism, layout, controller arrivals, rewards, the BFS."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import stp.data.generate.maze as maze_generator
from stp.data.d4rl import load_d4rl
from stp.data.episodes import DatasetError
from stp.data.generate.maze import generate_maze2d
from stp.data.generation import generate_dataset, generate_if_missing
from stp.data.paths import generated_dataset_path
from stp.data.sources import load_task_episodes
from stp.envs.maze import D4RL_GOAL_RADIUS, MAZE_LAYOUTS
from stp.envs.maze_controller import (
    SOLVE_THRESHOLD,
    WAYPOINT_JITTER,
    WaypointController,
    grid_distances,
)
from stp.tasks import get_task

UMAZE = MAZE_LAYOUTS["umaze"]
STEPS = 3000
MAX_PATH = 300
KEYS = {
    "observations": (STEPS, 4),
    "actions": (STEPS, 2),
    "rewards": (STEPS,),
    "terminals": (STEPS,),
    "timeouts": (STEPS,),
    "infos/goal": (STEPS, 2),
    "infos/qpos": (STEPS, 2),
    "infos/qvel": (STEPS, 2),
}


@pytest.fixture(scope="module")
def data() -> dict[str, np.ndarray]:
    return generate_maze2d(UMAZE, STEPS, seed=0, max_path_steps=MAX_PATH, progress=False)


def test_same_seed_same_data_other_seed_differs(data) -> None:
    again = generate_maze2d(UMAZE, STEPS, seed=0, max_path_steps=MAX_PATH, progress=False)
    assert set(again) == set(data)
    for key in data:
        np.testing.assert_array_equal(again[key], data[key], err_msg=key)
    other = generate_maze2d(UMAZE, 500, seed=1, max_path_steps=MAX_PATH, progress=False)
    assert not np.array_equal(other["observations"], data["observations"][:500])
    assert not np.array_equal(other["actions"], data["actions"][:500])


def test_keys_shapes_and_dtypes(data) -> None:
    assert set(data) == set(KEYS)
    for key, shape in KEYS.items():
        assert data[key].shape == shape, key
    for key in ("observations", "actions", "rewards", "infos/goal", "infos/qpos", "infos/qvel"):
        assert data[key].dtype == np.float32, key
        assert np.isfinite(data[key]).all(), key
    assert data["terminals"].dtype == bool and data["timeouts"].dtype == bool
    assert not data["terminals"].any()  # maze2d never terminates
    np.testing.assert_array_equal(data["infos/qpos"], data["observations"][:, :2])
    np.testing.assert_array_equal(data["infos/qvel"], data["observations"][:, 2:])


def test_actions_within_bounds_and_noisy(data) -> None:
    actions = data["actions"]
    assert actions.min() >= -1.0 and actions.max() <= 1.0
    assert actions.std() > 0.1
    assert (np.abs(actions) == 1.0).any()  # clipping happens with N(0, 0.5^2) noise


def step_to_step_action_change(data: dict[str, np.ndarray]) -> float:
    """Median |a_t - a_(t-1)| within paths: the PD action moves smoothly, noise does not."""
    actions, ends = data["actions"], data["timeouts"]
    same_path = ~ends[:-1]
    return float(np.median(np.abs(np.diff(actions, axis=0))[same_path]))


def test_actions_carry_d4rls_noise_and_the_check_sees_its_absence(data, monkeypatch) -> None:
    # N(0, 0.5^2) per step: differences of two draws have std 0.71, median |.| about 0.45
    # before clipping.
    assert step_to_step_action_change(data) > 0.25
    monkeypatch.setattr(maze_generator, "ACTION_NOISE", 0.0)
    quiet = generate_maze2d(UMAZE, 1000, seed=0, max_path_steps=MAX_PATH, progress=False)
    assert step_to_step_action_change(quiet) < 0.1


def test_waypoints_are_jittered_uniformly_as_d4rls(monkeypatch) -> None:
    controller = WaypointController(MAZE_LAYOUTS["large"], np.random.default_rng(0))
    offsets = []
    for _ in range(200):
        controller.set_target(MAZE_LAYOUTS["large"].cell_center(np.array([1, 1])), (7, 10))
        cells = [MAZE_LAYOUTS["large"].xy_to_cell(w) for w in controller.waypoints[:-1]]
        centres = np.array([MAZE_LAYOUTS["large"].cell_center(np.array(c)) for c in cells])
        offsets.append(np.array(controller.waypoints[:-1]) - centres)
    offsets = np.concatenate(offsets)  # every intermediate waypoint's offset from its cell
    assert np.abs(offsets).max() <= WAYPOINT_JITTER
    # U(-0.1, 0.1): standard deviation 0.1 / sqrt(3), within 5%.
    assert offsets.std(axis=0) == pytest.approx([WAYPOINT_JITTER / np.sqrt(3)] * 2, rel=0.05)
    np.testing.assert_array_equal(controller.waypoints[-1], controller.target_xy)  # not moved


def test_no_observation_inside_a_wall(data) -> None:
    assert not UMAZE.in_wall(data["observations"][:, :2]).any()


def test_arrivals_reach_the_controller_goal(data) -> None:
    timeouts = np.flatnonzero(data["timeouts"])
    # Steps since the previous timeout: a timeout is an arrival or a path-length cut.
    segment = np.diff(np.concatenate([[-1], timeouts]))
    distance = np.linalg.norm(
        data["observations"][timeouts, :2] - data["infos/goal"][timeouts], axis=1
    )
    arrived = distance < SOLVE_THRESHOLD + 1e-5
    assert np.all(arrived | (segment == MAX_PATH))
    assert arrived.sum() >= 5
    # Goals are free cell centres, fixed within a segment and changing after a timeout.
    goals = data["infos/goal"]
    cells = UMAZE.xy_to_cell(goals)
    assert not UMAZE.walls[cells[:, 0], cells[:, 1]].any()
    np.testing.assert_allclose(goals, UMAZE.cell_center(cells), atol=1e-6)
    changes = np.flatnonzero(np.any(goals[1:] != goals[:-1], axis=1))
    assert set(changes) <= set(timeouts)
    assert len(changes) >= 3


def test_rewards_relabelled_against_evaluation_goal(data) -> None:
    distance = np.linalg.norm(data["observations"][:, :2] - UMAZE.goal_xy, axis=1)
    np.testing.assert_array_equal(
        data["rewards"], (distance <= D4RL_GOAL_RADIUS).astype(np.float32)
    )
    assert data["rewards"].sum() > 0 and (data["rewards"] == 0).any()


def test_grid_distances_umaze_hand_checked() -> None:
    dist = grid_distances(UMAZE, (1, 1))
    assert dist[1, 1] == 0
    assert dist[1, 2] == 1
    assert dist[1, 3] == 2
    assert dist[2, 3] == 3
    assert dist[3, 3] == 4
    assert dist[3, 1] == 6
    assert np.isinf(dist[UMAZE.walls]).all()
    assert np.isfinite(dist[~UMAZE.walls]).all()


@pytest.mark.parametrize("name", sorted(MAZE_LAYOUTS))
def test_grid_distances_is_a_bfs(name: str) -> None:
    layout = MAZE_LAYOUTS[name]
    goal = layout.goal_cell
    dist = grid_distances(layout, goal)
    for row, col in layout.free_cells():
        neighbours = [
            dist[row + dr, col + dc]
            for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= row + dr < layout.rows and 0 <= col + dc < layout.cols
        ]
        finite = [d for d in neighbours if np.isfinite(d)]
        assert all(abs(d - dist[row, col]) <= 1 for d in finite)
        if (row, col) != goal:
            assert min(neighbours) == dist[row, col] - 1
    # Lower bound: never shorter than the Manhattan distance.
    free = layout.free_cells()
    manhattan = np.abs(free - np.array(goal)).sum(axis=1)
    assert np.all(dist[free[:, 0], free[:, 1]] >= manhattan)


def test_missing_generated_data_names_path_and_command(tmp_path: Path) -> None:
    task = get_task("maze2d-umaze")
    expected = generated_dataset_path(task.name, 400, 3, tmp_path)
    with pytest.raises(DatasetError) as info:
        load_task_episodes(task, data_dir=tmp_path, num_transitions=400, seed=3)
    message = str(info.value)
    assert "\n" not in message
    assert str(expected) in message
    assert "stp data generate maze2d-umaze --num-transitions 400 --seed 3" in message
    assert not expected.exists()


def test_generate_dataset_then_load(tmp_path: Path) -> None:
    task = get_task("maze2d-umaze")
    path = generate_dataset(task, num_transitions=400, seed=3, data_dir=tmp_path, progress=False)
    assert path == generated_dataset_path(task.name, 400, 3, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temp file left

    episodes = load_task_episodes(
        task, data_dir=tmp_path, num_transitions=400, seed=3, maze_paths="arrivals"
    )
    assert episodes.num_transitions == 400 and episodes.obs_dim == 4 and episodes.action_dim == 2
    assert episodes.source == str(path)
    direct = generate_maze2d(UMAZE, 400, 3, task.episode_length, progress=False)
    np.testing.assert_array_equal(episodes.observations, direct["observations"])
    np.testing.assert_array_equal(episodes.rewards, direct["rewards"])
    # Episodes are the controller's paths between arrivals.
    ends = np.flatnonzero(direct["timeouts"])
    np.testing.assert_array_equal(episodes.starts[1 : len(ends) + 1], ends[ends < 399] + 1)
    assert episodes.lengths.sum() == 400
    # An explicit path loads the same file.
    np.testing.assert_array_equal(load_d4rl(path).observations, episodes.observations)


def test_generate_if_missing(tmp_path: Path) -> None:
    task = get_task("maze2d-umaze")
    path = generate_if_missing(task, 300, seed=4, data_dir=tmp_path, progress=False)
    assert path == generated_dataset_path(task.name, 300, 4, tmp_path) and path.is_file()
    episodes = load_task_episodes(
        task, data_dir=tmp_path, num_transitions=300, seed=4, maze_paths="arrivals"
    )
    assert episodes.num_transitions == 300
    # A second call finds the file and leaves it as it is.
    stamp = path.stat().st_mtime_ns
    assert generate_if_missing(task, 300, seed=4, data_dir=tmp_path) == path
    assert path.stat().st_mtime_ns == stamp
