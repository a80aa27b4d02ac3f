"""The direction-following ant that collects AntMaze data."""

from __future__ import annotations

import numpy as np
import pytest

from stp.envs.ant_direction import DirectionFollowingAnt, direction_frame


def test_direction_following_ant_is_d4rl_ant_rewarded_for_velocity_along_the_command():
    env = DirectionFollowingAnt(episode_length=250, redraw_every=100)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (27,)
    assert env.unwrapped.dt == pytest.approx(0.1)  # D4RL's ant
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
