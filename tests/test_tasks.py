"""The task registry matches the paper and every domain's environment can be built."""

import gymnasium as gym
import numpy as np
import pytest

from stp.tasks import TASKS, get_task

# (H, M, K) per domain, from the paper's planning settings; C = 30 everywhere.
PAPER_SETTINGS = {
    "maze2d": (32, 15, 3),
    "antmaze": (40, 25, 2),
    "locomotion": (4, 1, 3),
    "kitchen": (32, 4, 3),
    "adroit": (32, 2, 3),
}


@pytest.mark.parametrize("name", list(TASKS))
def test_task_fields_are_sane(name):
    task = TASKS[name]
    assert task.name == name
    assert task.domain in PAPER_SETTINGS
    assert task.horizon >= 2
    assert task.stride >= 1
    assert task.sampling_steps >= 1
    assert task.candidates >= 1
    assert task.episode_length >= 1
    assert task.ref_max_score > task.ref_min_score
    assert 0.0 < task.discount <= 1.0


@pytest.mark.parametrize("name", list(TASKS))
def test_task_matches_paper(name):
    task = TASKS[name]
    assert (task.horizon, task.stride, task.sampling_steps) == PAPER_SETTINGS[task.domain]
    assert task.candidates == 30


def test_every_domain_has_tasks():
    assert {task.domain for task in TASKS.values()} == set(PAPER_SETTINGS)


@pytest.mark.parametrize("name", list(TASKS))
def test_normalize_score_endpoints(name):
    task = TASKS[name]
    assert task.normalize_score(task.ref_min_score) == pytest.approx(0.0)
    assert task.normalize_score(task.ref_max_score) == pytest.approx(100.0)


def test_get_task_unknown_lists_known_tasks():
    with pytest.raises(ValueError, match="nope") as excinfo:
        get_task("nope")
    message = str(excinfo.value)
    for name in TASKS:
        assert name in message


def test_get_task_returns_registry_entry():
    assert get_task("hopper-medium") is TASKS["hopper-medium"]


@pytest.mark.parametrize(
    "name", ["maze2d-umaze", "antmaze-medium-play", "hopper-medium", "kitchen-mixed", "pen-expert"]
)
def test_make_env_resets_and_steps(name):
    task = get_task(name)
    env = task.make_env()
    try:
        assert _time_limit(env) == task.episode_length
        obs, _ = env.reset(seed=0)
        assert _all_finite(obs)
        env.action_space.seed(0)
        obs, reward, _terminated, _truncated, _info = env.step(env.action_space.sample())
        assert _all_finite(obs)
        assert np.isfinite(reward)
    finally:
        env.close()


def _time_limit(env: gym.Env) -> int | None:
    """`max_episode_steps` of the outermost TimeLimit wrapper, if any."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            return env._max_episode_steps
        env = env.env
    return None


def _all_finite(obs) -> bool:
    """True when every array in a (possibly dict) observation is finite."""
    if isinstance(obs, dict):
        return all(_all_finite(value) for value in obs.values())
    return bool(np.all(np.isfinite(obs)))
