"""FrankaKitchen builds under the installed mujoco and yields flat D4RL-style observations."""

import numpy as np

from stp.envs.kitchen import flatten_kitchen_obs, patch_mujoco_utils
from stp.tasks import get_task

KITCHEN_OBS_DIM = 59  # 9 robot qpos + 9 robot qvel + 21 object qpos + 20 object qvel


def test_kitchen_env_resets_and_steps_with_flat_obs():
    patch_mujoco_utils()  # idempotent: already applied at import
    env = get_task("kitchen-mixed").make_env()
    try:
        assert env.observation_space.shape == (KITCHEN_OBS_DIM,)
        obs, _ = env.reset(seed=0)
        env.action_space.seed(0)
        assert obs.shape == (KITCHEN_OBS_DIM,)
        assert obs.dtype == np.float64
        assert np.all(np.isfinite(obs))
        for _ in range(5):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert obs.shape == (KITCHEN_OBS_DIM,)
            assert np.all(np.isfinite(obs))
            assert np.isfinite(reward)
            assert not (terminated or truncated)
        assert info["tasks_to_complete"]  # nothing solved by 5 random steps
    finally:
        env.close()


def test_flatten_kitchen_obs_copies_observation_entry():
    raw = {"observation": np.arange(3, dtype=np.float32), "achieved_goal": {}}
    flat = flatten_kitchen_obs(raw)
    assert flat.dtype == np.float64
    np.testing.assert_array_equal(flat, [0.0, 1.0, 2.0])
    flat[0] = 5.0
    assert raw["observation"][0] == 0.0
