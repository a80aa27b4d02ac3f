"""FrankaKitchen (gymnasium-robotics) as D4RL's kitchen: 30-dim states, D4RL's episodes.

State. D4RL's kitchen files observe 60 dims: robot joint positions (9), object positions
(21) and a 30-dim goal vector that is constant within a task; they record no velocities.
FrankaKitchen-v1 observes 59: robot positions (9), robot velocities (9), object
positions (21), object velocities (20). The only state all three sources (D4RL files,
Minari datasets, the live environment) can give is the positions, so that is the state
planned over: robot (9) ++ objects (21), `KITCHEN_STATE_DIM` = 30. It is laid out like
the simulator's qpos, so FrankaKitchen's own task indices (`OBS_ELEMENT_INDICES`)
address it. The goal vector is dropped: it is the same in every state of a task.

Episodes follow D4RL's evaluation: 280 steps; a target task scores 1 on the step it is
completed and is then removed; the episode ends when all four are done. The return is
the number of tasks completed (0..4), so the normalised score is 25 x tasks.
`satisfied_task_count` is D4RL's Markovian dataset reward instead: the number of target
tasks satisfied in a state, judged with FrankaKitchen's goals and threshold.

Under mujoco >= 3.14, `model.jnt_type[i]` is an np.int32 that `x in (mjtJoint...)` no
longer matches, so gymnasium-robotics 1.4's `mujoco_utils.{get,set}_joint_{qpos,qvel}`
fail an assertion and FrankaKitchen-v1 cannot even be made. Importing this module
replaces those four functions with copies that cast the joint type with `int()`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (
    BONUS_THRESH,
    OBS_ELEMENT_GOALS,
    OBS_ELEMENT_INDICES,
)
from gymnasium_robotics.utils import mujoco_utils

KITCHEN_STATE_DIM = 30  # robot joint positions (9) + object positions (21)
FRANKA_OBS_DIM = 59  # FrankaKitchen-v1's "observation": positions and velocities
FRANKA_ROBOT_POSITIONS = slice(0, 9)  # in FrankaKitchen-v1's observation
FRANKA_OBJECT_POSITIONS = slice(18, 39)  # after the robot's 9 velocities
# D4RL's evaluation protocol (FrankaKitchen-v1's defaults, spelled out so they stay).
D4RL_EPISODE_RULES = {"remove_task_when_completed": True, "terminate_on_tasks_completed": True}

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


def kitchen_state(observation: np.ndarray) -> np.ndarray:
    """FrankaKitchen-v1's 59-dim observations (..., 59) -> the 30-dim states (..., 30)."""
    observation = np.asarray(observation)
    return np.concatenate(
        [observation[..., FRANKA_ROBOT_POSITIONS], observation[..., FRANKA_OBJECT_POSITIONS]],
        axis=-1,
    )


def satisfied_task_count(states: np.ndarray, tasks: list[str]) -> np.ndarray:
    """D4RL's kitchen reward per state (..., 30): how many of `tasks` are within reach.

    A task is satisfied when its elements lie within FrankaKitchen's `BONUS_THRESH`
    (Euclidean) of their goal, as both FrankaKitchen-v1 and D4RL judge completion.
    """
    states = np.asarray(states)
    count = np.zeros(states.shape[:-1], dtype=np.float32)
    for task in tasks:
        distance = np.linalg.norm(
            states[..., OBS_ELEMENT_INDICES[task]] - OBS_ELEMENT_GOALS[task], axis=-1
        )
        count += distance < BONUS_THRESH
    return count


class KitchenStateObservation(gym.ObservationWrapper):
    """Replaces FrankaKitchen's dict observation by its 30-dim state (`kitchen_state`)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(KITCHEN_STATE_DIM,), dtype=np.float64
        )

    def observation(self, observation: dict[str, Any]) -> np.ndarray:
        # A copy (float64): the environment reuses its observation buffers.
        return kitchen_state(np.array(observation["observation"], dtype=np.float64))


def make_kitchen_env(env_id: str, episode_length: int, **env_kwargs: Any) -> gym.Env:
    """FrankaKitchen `env_id` with D4RL's episode rules, truncated at `episode_length`."""
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make(
        env_id,
        max_episode_steps=episode_length,
        # The checker only warns that KitchenEnv reuses its observation arrays between
        # calls; KitchenStateObservation hands out copies.
        disable_env_checker=True,
        **{**D4RL_EPISODE_RULES, **env_kwargs},
    )
    return KitchenStateObservation(env)
