"""The policy object: a user's own loop plays `stp evaluate`'s episodes."""

from __future__ import annotations

import json

import numpy as np
import pytest

import stp
from stp.evaluation.evaluate import evaluate_run
from stp.planning.config import PlannerConfig


@pytest.fixture
def run_dir(tiny_run):
    return tiny_run


def test_own_loop_plays_the_same_episode_as_stp_evaluate(run_dir):
    policy = stp.load_policy(run_dir, candidates=3)
    env = policy.run.task.make_env()
    observation, _ = env.reset(seed=0)
    policy.reset()
    total, done = 0.0, False
    while not done:
        action = policy.act(observation)
        assert action.shape == env.action_space.shape
        assert policy.last_plan.shape == (policy.run.horizon, observation.shape[0])
        np.testing.assert_allclose(policy.last_plan[0], observation, atol=1e-5)  # token 0
        observation, reward, terminated, truncated, _ = env.step(action)
        total, done = total + float(reward), terminated or truncated
    env.close()
    _, out = evaluate_run(
        run_dir, PlannerConfig(candidates=3), episodes=1, parallel=1, plot=False, progress=False
    )
    assert json.loads(out.read_text())["returns"] == [total]


def test_batched_acting_and_its_checks(run_dir):
    policy = stp.load_policy(run_dir, candidates=2, sampling_steps=1, warm_start=False)
    assert policy.config.sampling_steps == 1 and policy.config.warm_start is False
    observations = np.array([[1.0, -1.0, 0.0, 0.0], [0.5, 1.0, 0.1, 0.0]], np.float32)
    actions = policy.act_batch(observations)
    assert actions.shape == (2, 2) and policy.last_plan.shape == (2, policy.run.horizon, 4)
    with pytest.raises(ValueError, match="call reset\\(\\) when the batch changes"):
        policy.act_batch(observations[:1])
    with pytest.raises(ValueError, match="act_batch"):
        policy.act(observations)
    policy.reset()
    assert policy.last_plan is None
    with pytest.raises(ValueError, match="trained on 4"):
        policy.act(np.zeros(5, np.float32))
    with pytest.raises(ValueError, match="invalid option"):
        stp.load_policy(run_dir, candidates=0)
