"""FrankaKitchen builds under the installed mujoco, observes the 30-dim state and plays
D4RL's episodes (each target scores once, the episode ends when all four are done)."""

import gymnasium as gym
import numpy as np
import pytest
from user_formats import place_on_goal

from stp.envs.kitchen import (
    KITCHEN_STATE_DIM,
    kitchen_state,
    patch_mujoco_utils,
    satisfied_task_count,
)
from stp.tasks import get_task

MIXED = ["microwave", "kettle", "bottom burner", "light switch"]


@pytest.fixture
def kitchen_mixed():
    env = get_task("kitchen-mixed").make_env()
    env.reset(seed=0)
    env.action_space.seed(0)
    yield env
    env.close()


def test_kitchen_env_observes_robot_and_object_positions(kitchen_mixed):
    patch_mujoco_utils()  # idempotent: already applied at import
    env = kitchen_mixed
    assert env.observation_space.shape == (KITCHEN_STATE_DIM,)
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs.shape == (KITCHEN_STATE_DIM,) and obs.dtype == np.float64
        # The state is the simulator's qpos (robot 9 + objects 21) up to observation noise.
        np.testing.assert_allclose(obs, env.unwrapped.data.qpos, atol=0.02)
        assert reward == 0.0 and not (terminated or truncated)
    assert sorted(info["tasks_to_complete"]) == sorted(MIXED)  # nothing solved at random


def test_kitchen_state_keeps_positions_of_the_59_dim_observation():
    observation = np.arange(59.0)
    expected = [*range(9), *range(18, 39)]  # robot positions, then object positions
    np.testing.assert_array_equal(kitchen_state(observation), expected)
    np.testing.assert_array_equal(kitchen_state(np.stack([observation] * 2))[1], expected)


def test_each_target_scores_once_and_the_episode_ends_when_all_are_done(kitchen_mixed):
    env = kitchen_mixed
    assert env.spec.max_episode_steps == 280  # D4RL's episode length
    place_on_goal(env, "microwave")
    rewards = [env.step(np.zeros(9))[1] for _ in range(3)]
    # Completed once, then removed: it stays open but scores no more (D4RL's rule).
    assert rewards == [1.0, 0.0, 0.0]
    for target in ("kettle", "bottom burner"):
        place_on_goal(env, target)
    _, reward, terminated, _, info = env.step(np.zeros(9))
    assert reward == 2.0 and not terminated and info["tasks_to_complete"] == ["light switch"]
    place_on_goal(env, "light switch")
    _, reward, terminated, _, _ = env.step(np.zeros(9))
    assert reward == 1.0 and terminated  # return 4: the normalised score 100
    assert get_task("kitchen-mixed").normalize_score(4.0) == 100.0
    assert get_task("kitchen-mixed").normalize_score(1.0) == 25.0


def test_satisfied_task_count_matches_frankakitchens_own_reward():
    """Without task removal FrankaKitchen-v1 rewards the number of targets satisfied in
    the state it steps into: D4RL's dataset reward, which `satisfied_task_count` gives."""
    env = gym.make(
        "FrankaKitchen-v1",
        tasks_to_complete=MIXED,
        remove_task_when_completed=False,
        disable_env_checker=True,
    )
    env.reset(seed=1)
    counts, expected = [], []
    for target in [None, "microwave", None, "slide cabinet", "kettle", "light switch"]:
        if target is not None:
            place_on_goal(env, target)
        obs, reward, *_ = env.step(np.zeros(9))
        counts.append(float(satisfied_task_count(kitchen_state(obs["observation"]), MIXED)))
        expected.append(reward)
    env.close()
    assert expected == [0.0, 1.0, 1.0, 1.0, 2.0, 3.0]  # the slide cabinet is not a target
    assert counts == expected
