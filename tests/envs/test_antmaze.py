"""AntMaze follows D4RL antmaze-v2's evaluation protocol and observation layout."""

from __future__ import annotations

import numpy as np
import pytest

from stp.envs.ant_direction import DirectionFollowingAnt, direction_frame
from stp.envs.antmaze import ANTMAZE_LAYOUTS, AntMazeEnv, make_antmaze_env
from stp.envs.layouts import task_layout
from stp.envs.maze import feasibility_penalty
from stp.tasks import get_task


@pytest.mark.parametrize("maze", ["medium", "large"])
def test_reset_starts_at_cell_1_1_with_the_goal_at_the_evaluation_cell(maze: str):
    env = make_antmaze_env(maze, 1000)
    layout = ANTMAZE_LAYOUTS[maze]
    goals = []
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        assert obs.shape == (29,)
        start = layout.cell_center(np.array((1, 1)))
        assert np.all(np.abs(obs[:2] - start) <= 0.1 + 1e-9)  # D4RL's qpos jitter only
        goals.append(info["goal"])
    offset = np.array(goals) - layout.goal_xy
    # D4RL's goal noise U(0, 1) + U(0, 0.5) towards +x and (mirrored) -y.
    assert np.all((offset[:, 0] >= 0) & (offset[:, 0] <= 1.5))
    assert np.all((offset[:, 1] <= 0) & (offset[:, 1] >= -1.5))
    assert len({tuple(g) for g in goals}) == 20  # a new goal every episode


def test_observation_is_d4rl_layout_and_the_episode_ends_on_arrival():
    env = AntMazeEnv(ANTMAZE_LAYOUTS["medium"])
    obs, info = env.reset(seed=0)
    data = env.unwrapped.data
    np.testing.assert_allclose(obs, np.concatenate([data.qpos[:15], data.qvel[:14]]))
    obs, reward, terminated, _, step_info = env.step(np.zeros(8))
    assert reward == 0.0 and not terminated and not step_info["success"]
    # Put the torso 0.4 from the goal: within D4RL's 0.5 (gymnasium's own radius is 0.45).
    ant = env.unwrapped.ant_env
    qpos, qvel = data.qpos.copy(), data.qvel.copy()
    qpos[:2] = info["goal"] + np.array([0.4, 0.0])
    ant.set_state(qpos, qvel * 0)
    _, reward, terminated, _, step_info = env.step(np.zeros(8))
    assert reward == 1.0 and terminated and step_info["success"]


def test_collection_start_cells_and_goal_cells_are_honoured():
    env = AntMazeEnv(ANTMAZE_LAYOUTS["large"], terminate_on_success=False)
    layout = ANTMAZE_LAYOUTS["large"]
    obs, info = env.reset(seed=3, options={"reset_cell": (7, 4), "goal_cell": (3, 10)})
    assert tuple(layout.xy_to_cell(obs[:2])) == (7, 4)
    assert tuple(layout.xy_to_cell(info["goal"])) == (3, 10)


def test_feasibility_uses_antmaze_cells_of_size_4():
    layout = task_layout(get_task("antmaze-medium-play"))
    assert layout is not None and layout.cell_size == 4.0
    corridor = layout.cell_center(np.array([(1, 1), (1, 2)]))  # two free cells in a row
    through_wall = layout.cell_center(np.array([(1, 2), (1, 3), (1, 4)]))  # (1, 3) is a wall
    assert feasibility_penalty(layout, corridor[None]).item() == 0.0
    assert feasibility_penalty(layout, through_wall[None]).item() == 1.0


def test_direction_following_ant_rewards_velocity_along_the_command():
    env = DirectionFollowingAnt(episode_length=250, redraw_every=100)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (27,)
    first = env.direction.copy()
    for step in range(100):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        assert reward == pytest.approx(info["velocity_along"])  # OGBench's reward, alone
        if step < 99:
            assert np.array_equal(env.direction, first)
    assert not np.array_equal(env.direction, first)  # redrawn after 100 steps
    np.testing.assert_allclose(np.linalg.norm(env.direction), 1.0)
    velocity = np.array([info["x_velocity"], info["y_velocity"]])
    assert info["velocity_along"] == pytest.approx(velocity @ first)


def test_direction_frame_turns_the_world_so_the_command_points_along_x():
    """An ant turned by theta and commanded along theta looks like the unturned one along +x."""
    rng = np.random.default_rng(0)
    body = rng.normal(size=27)
    body[1:5] /= np.linalg.norm(body[1:5])
    np.testing.assert_allclose(direction_frame(body, np.array([1.0, 0.0])), body, rtol=1e-6)
    theta = 0.7
    c, s = np.cos(theta / 2), np.sin(theta / 2)
    w, x, y, z = body[1:5]
    turned = body.copy()
    turned[1:5] = [c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w]
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    turned[13:15] = rot @ body[13:15]
    command = np.array([np.cos(theta), np.sin(theta)])
    np.testing.assert_allclose(direction_frame(turned, command), body, atol=1e-6)
    batch = direction_frame(np.stack([turned, body]), np.stack([command, [1.0, 0.0]]))
    np.testing.assert_allclose(batch, np.stack([body, body]), atol=1e-6)
