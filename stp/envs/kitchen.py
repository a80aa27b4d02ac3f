"""FrankaKitchen (gymnasium-robotics) with flat D4RL-style observations.

Under mujoco >= 3.14, `model.jnt_type[i]` is an np.int32 that `x in (mjtJoint...)` no
longer matches, so gymnasium-robotics 1.4's `mujoco_utils.{get,set}_joint_{qpos,qvel}`
fail an assertion and FrankaKitchen-v1 cannot even be made. Importing this module
replaces those four functions with copies that cast the joint type with `int()`.
`make_kitchen_env` also flattens the dict observation to its 59-dim "observation" entry.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium_robotics.utils import mujoco_utils

_PATCH_MARK = "_stp_joint_type_patch"


def _joint_slice(model: Any, name: str, *, velocity: bool) -> slice:
    """The qpos (or qvel) slice of joint `name`, with the joint type cast to int."""
    joint_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
    assert joint_id != -1, f"Joint with name '{name}' is not part of the model!"
    joint_type = int(model.jnt_type[joint_id])
    if joint_type == int(mujoco.mjtJoint.mjJNT_FREE):
        ndim = 6 if velocity else 7
    elif joint_type == int(mujoco.mjtJoint.mjJNT_BALL):
        ndim = 3 if velocity else 4  # upstream get_joint_qvel wrongly reads 4 for ball joints
    else:
        assert joint_type in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        ndim = 1
    start = int(model.jnt_dofadr[joint_id] if velocity else model.jnt_qposadr[joint_id])
    return slice(start, start + ndim)


def _set(target: np.ndarray, idx: slice, name: str, value: Any) -> None:
    value = np.array(value)
    ndim = idx.stop - idx.start
    if ndim > 1:
        assert value.shape == (ndim,), f"Value has incorrect shape {name}: {value}"
    target[idx] = value


def get_joint_qpos(model: Any, data: Any, name: str) -> np.ndarray:
    """Fixed `mujoco_utils.get_joint_qpos`."""
    return data.qpos[_joint_slice(model, name, velocity=False)].copy()


def get_joint_qvel(model: Any, data: Any, name: str) -> np.ndarray:
    """Fixed `mujoco_utils.get_joint_qvel`."""
    return data.qvel[_joint_slice(model, name, velocity=True)].copy()


def set_joint_qpos(model: Any, data: Any, name: str, value: Any) -> None:
    """Fixed `mujoco_utils.set_joint_qpos`."""
    _set(data.qpos, _joint_slice(model, name, velocity=False), name, value)


def set_joint_qvel(model: Any, data: Any, name: str, value: Any) -> None:
    """Fixed `mujoco_utils.set_joint_qvel`."""
    _set(data.qvel, _joint_slice(model, name, velocity=True), name, value)


def patch_mujoco_utils() -> None:
    """Install the fixed joint accessors into `gymnasium_robotics.utils.mujoco_utils`.

    Idempotent. Patching the module attributes suffices: `robot_get_obs` (imported by
    name in franka_env) looks them up in that module, and the other envs call them
    through the module (`self._utils`); no gymnasium-robotics module imports them by name.
    """
    if getattr(mujoco_utils, _PATCH_MARK, False):
        return
    mujoco_utils.get_joint_qpos = get_joint_qpos
    mujoco_utils.get_joint_qvel = get_joint_qvel
    mujoco_utils.set_joint_qpos = set_joint_qpos
    mujoco_utils.set_joint_qvel = set_joint_qvel
    setattr(mujoco_utils, _PATCH_MARK, True)


patch_mujoco_utils()


def flatten_kitchen_obs(obs: dict[str, Any]) -> np.ndarray:
    """The 59-dim robot + object state (qpos, qvel) of a FrankaKitchen dict observation."""
    return np.array(obs["observation"], dtype=np.float64)  # a copy: the env reuses its buffer


class FlatKitchenObservation(gym.ObservationWrapper):
    """Replaces FrankaKitchen's dict observation by `flatten_kitchen_obs`."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.observation_space["observation"]
        self.observation_space = gym.spaces.Box(
            low=space.low.astype(np.float64),
            high=space.high.astype(np.float64),
            dtype=np.float64,
        )

    def observation(self, observation: dict[str, Any]) -> np.ndarray:
        return flatten_kitchen_obs(observation)


def make_kitchen_env(env_id: str, episode_length: int, **env_kwargs: Any) -> gym.Env:
    """FrankaKitchen `env_id`, truncated at `episode_length`, with flat observations."""
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make(
        env_id,
        max_episode_steps=episode_length,
        # The checker only warns that KitchenEnv reuses its observation arrays between
        # calls; FlatKitchenObservation hands out copies.
        disable_env_checker=True,
        **env_kwargs,
    )
    return FlatKitchenObservation(env)
