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


# D4RL's REF_MIN_SCORE / REF_MAX_SCORE (d4rl/infos.py) for the dataset each task names.
D4RL_REFERENCES = {
    "maze2d-umaze-sparse-v1": (23.85, 161.86),
    "maze2d-medium-sparse-v1": (13.13, 277.39),
    "maze2d-large-sparse-v1": (6.7, 273.99),
    **{f"antmaze-{m}-{k}-v2": (0.0, 1.0) for m in ("medium", "large") for k in ("play", "diverse")},
    **{f"hopper-{k}-v2": (-20.272305, 3234.3) for k in ("medium", "medium-replay")},
    **{f"walker2d-{k}-v2": (1.629008, 4592.3) for k in ("medium", "medium-replay")},
    **{f"halfcheetah-{k}-v2": (-280.178953, 12135.0) for k in ("medium", "medium-replay")},
    "kitchen-mixed-v0": (0.0, 4.0),
    "kitchen-partial-v0": (0.0, 4.0),
    "pen-expert-v1": (96.262799, 3076.8331017826877),
    "door-expert-v1": (-56.512833, 2880.5693087298737),
    "hammer-expert-v1": (-274.856578, 12794.134825156867),
    "relocate-expert-v1": (-6.425911, 4233.877797728884),
}


def test_every_task_uses_d4rls_reference_returns():
    assert sorted(t.d4rl_name for t in TASKS.values()) == sorted(D4RL_REFERENCES)
    for task in TASKS.values():
        assert (task.ref_min_score, task.ref_max_score) == D4RL_REFERENCES[task.d4rl_name], task
