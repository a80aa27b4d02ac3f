"""A direction-following ant: the low-level skill AntMaze data are collected with.

D4RL's collector fed its ant policy the relative waypoint rescaled to norm 10, so the
policy only ever saw a direction; OGBench trains that skill directly. Here D4RL's ant
(envs/d4rl_ant.py, 0.1 s per step) is rewarded, as OGBench's `GymXYWrapper` rewards its
ant (also D4RL's physics), for its
torso's xy velocity along a commanded unit direction and nothing else (no survive bonus,
no control cost; the episode still ends when the ant is unhealthy), the direction being
redrawn uniformly every `redraw_every` steps.

The policy sees its body in the commanded direction's frame (`direction_frame`): the
floor is flat and isotropic, so turning the world until the command points along +x
changes nothing physical, and every command becomes "run along +x". D4RL's collector fed
the body plus 10 x the unit vector to the waypoint instead; the two carry the same
information. Measured with gymnasium's Ant-v4 (SAC, one gradient step per two
environment steps): with its survive bonus and full control cost, and the direction fed
as two extra inputs, the mean action moved 0.03 m/s along the command after 150k steps
(it learned to stand); with the command frame and a fifth of the control cost, 0.12 m/s.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from stp.envs.d4rl_ant import make_d4rl_ant

DIRECTION_REDRAW_STEPS = 100  # OGBench's period between commanded directions
BODY_DIMS = 27  # qpos[2:15] + qvel[:14]: the ant without its xy position
_QUATERNION = slice(1, 5)  # torso orientation (w, x, y, z) within the body vector
_LINEAR_XY = slice(13, 15)  # torso xy velocity, world frame (MuJoCo's free joint)


def direction_frame(body: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """(..., 27) body state, (..., 2) unit direction -> the body with the world turned
    so that `direction` points along +x.

    Only the torso's orientation and its world-frame xy velocity change; MuJoCo gives
    a free joint's angular velocity in the body's own frame, and joints are relative.
    """
    body = np.array(body, dtype=np.float64, copy=True)
    half = -0.5 * np.arctan2(direction[..., 1], direction[..., 0])
    c, s = np.cos(half), np.sin(half)
    w, x, y, z = np.moveaxis(body[..., _QUATERNION], -1, 0)
    # (c, 0, 0, s) * (w, x, y, z): a turn about the vertical axis, applied in world frame.
    body[..., _QUATERNION] = np.stack(
        [c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w], axis=-1
    )
    cos, sin = np.cos(2 * half), np.sin(2 * half)
    vx, vy = body[..., 13].copy(), body[..., 14].copy()
    body[..., 13], body[..., 14] = cos * vx - sin * vy, sin * vx + cos * vy
    return body.astype(np.float32)


class DirectionFollowingAnt(gym.Wrapper):
    """D4RL's ant rewarded for moving along a commanded direction (redrawn every 100 steps);
    it observes its body without x, y, in the command's frame."""

    def __init__(self, episode_length: int = 1000, redraw_every: int = DIRECTION_REDRAW_STEPS):
        super().__init__(gym.wrappers.TimeLimit(make_d4rl_ant(), episode_length))
        self.redraw_every = redraw_every
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (BODY_DIMS,), np.float32)
        self.direction = np.array([1.0, 0.0])
        self._steps = 0

    def _draw_direction(self) -> None:
        angle = self.np_random.uniform(-np.pi, np.pi)
        self.direction = np.array([np.cos(angle), np.sin(angle)])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        body = obs[2:]
        self._steps = 0
        self._draw_direction()
        return direction_frame(body, self.direction), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(action)
        body = obs[2:]
        velocity = np.array([info["x_velocity"], info["y_velocity"]])
        along = float(velocity @ self.direction)
        reward = along
        info["velocity_along"] = along
        self._steps += 1
        if self._steps % self.redraw_every == 0:
            self._draw_direction()
        return direction_frame(body, self.direction), reward, terminated, truncated, info
