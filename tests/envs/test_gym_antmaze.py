"""gymnasium-robotics' AntMaze (where Minari's antmaze data were recorded) scored as D4RL's."""

from __future__ import annotations

import numpy as np

from stp.envs.gym_antmaze import GYM_ANTMAZE_LAYOUTS, GymAntMazeEnv, make_gym_antmaze_env


def test_reset_starts_at_cell_1_1_with_the_goal_at_the_evaluation_cell():
    env = make_gym_antmaze_env("medium", 1000)
    layout = GYM_ANTMAZE_LAYOUTS["medium"]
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
    env = GymAntMazeEnv(GYM_ANTMAZE_LAYOUTS["medium"])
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
    layout = GYM_ANTMAZE_LAYOUTS["large"]
    env = GymAntMazeEnv(layout, terminate_on_success=False)
    obs, info = env.reset(seed=3, options={"reset_cell": (7, 4), "goal_cell": (3, 10)})
    assert tuple(layout.xy_to_cell(obs[:2])) == (7, 4)
    assert tuple(layout.xy_to_cell(info["goal"])) == (3, 10)


def test_the_mirrored_frame_maps_d4rl_positions():
    """x_g = x_d + 6 - 2W, y_g = 2L - 6 - y_d (REFERENCES: D4RL ant physics)."""
    from stp.envs.antmaze import ANTMAZE_LAYOUTS

    for maze, gym_layout in GYM_ANTMAZE_LAYOUTS.items():
        d4rl = ANTMAZE_LAYOUTS[maze]
        cells = d4rl.free_cells()
        xd, yd = d4rl.cell_center(cells).T
        xg, yg = gym_layout.cell_center(cells).T
        np.testing.assert_allclose(xg, xd + 6 - 2 * d4rl.cols)
        np.testing.assert_allclose(yg, 2 * d4rl.rows - 6 - yd)
