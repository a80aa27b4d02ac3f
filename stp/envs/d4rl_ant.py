"""D4RL's ant: the robot that recorded D4RL's antmaze files, hosted by Gymnasium's Ant-v5.

Gymnasium's Ant is a different robot from D4RL's: it steps 0.05 s with 150a N·m of
torque and jumps over AntMaze's 2 m walls, where D4RL's steps 0.1 s (timestep 0.02, RK4,
frame skip 5) with 30a N·m and stays below about 1 m (measured, ../shared/REFERENCES.md
"D4RL ant physics"). `assets/d4rl_ant.xml` restates D4RL's model; Ant-v5 loads it, resets
it with D4RL's noise (qpos + U(-0.1, 0.1), qvel + 0.1 N(0, 1)) and observes D4RL's 29
dimensions (qpos[:15] + qvel[:14]); `D4RLActions` maps [-1, 1] to torques as D4RL's
`NormalizedBoxEnv` does, in float64 (float32 rescaling drifts by metres over 300 steps).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium.envs.mujoco.ant_v5 import AntEnv

from stp.envs.rollout import action_bounds

ANT_XML = Path(__file__).parent / "assets" / "d4rl_ant.xml"
FRAME_SKIP = 5  # d4rl/locomotion/ant.py: 5 x 0.02 s = 0.1 s per environment step
ACTION_DIM = 8
OBS_DIM = 29  # qpos[:15] (x, y, z, torso quaternion w x y z, 8 joint angles) + qvel[:14]


class D4RLActions(gym.ActionWrapper):
    """Actions in [-1, 1], mapped to the motors' range as D4RL's wrapper maps them:
    low + (a + 1) / 2 (high - low), clipped, in float64."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        low, high = action_bounds(env)
        self._low = low.astype(np.float64)
        self._high = high.astype(np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, low.shape, np.float32)

    def action(self, action: np.ndarray) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64)
        scaled = self._low + (action + 1.0) * 0.5 * (self._high - self._low)
        return np.clip(scaled, self._low, self._high)


def make_d4rl_ant(xml_file: Path = ANT_XML, terminate_when_unhealthy: bool = True) -> gym.Env:
    """D4RL's ant (optionally inside a maze written by `stp.envs.antmaze.maze_xml`), no time
    limit, rewarded as Ant-v5 (callers replace the reward with their own).

    `terminate_when_unhealthy` ends an episode when the torso leaves z in [0.2, 1.0], the
    rule of D4RL's AntEnv that its AntMaze discards.
    """
    env = AntEnv(
        xml_file=str(xml_file.resolve()),
        frame_skip=FRAME_SKIP,
        exclude_current_positions_from_observation=False,
        include_cfrc_ext_in_observation=False,
        terminate_when_unhealthy=terminate_when_unhealthy,
    )
    return D4RLActions(env)
