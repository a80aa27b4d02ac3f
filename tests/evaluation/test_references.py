"""The scripted experts and random references on the evaluation's own resets."""

from __future__ import annotations

import numpy as np
import pytest

from stp.evaluation.references import reference_returns, reference_rewards
from stp.tasks import get_task

UMAZE = get_task("maze2d-umaze")


def test_expert_reaches_the_goal_and_random_mostly_does_not() -> None:
    expert = reference_rewards(UMAZE, "expert", episodes=4, seed=1)
    random = reference_rewards(UMAZE, "random", episodes=4, seed=1)
    assert expert.shape == random.shape == (4, UMAZE.episode_length)
    assert (expert.sum(axis=1) > 100).all()  # arrives and stays (D4RL's sum)
    assert random.sum() < expert.sum() / 4


def test_episode_rewards_depend_only_on_their_seed() -> None:
    both = reference_rewards(UMAZE, "expert", episodes=2, seed=3)
    second = reference_rewards(UMAZE, "expert", episodes=1, seed=4)
    np.testing.assert_array_equal(both[1], second[0])


def test_summaries_use_the_tasks_normalisation() -> None:
    results = reference_returns(UMAZE, episodes=2, seed=1)
    rewards = reference_rewards(UMAZE, "expert", episodes=2, seed=1)
    expected = np.mean([UMAZE.normalize_score(r) for r in rewards.sum(axis=1)])
    assert results["expert"].score_mean == pytest.approx(expected)
    assert results["expert"].success_rate == 1.0


def test_refuses_other_domains_and_policies() -> None:
    with pytest.raises(ValueError, match="maze2d and kitchen tasks"):
        reference_rewards(get_task("hopper-medium"), "expert", 1)
    with pytest.raises(ValueError, match="unknown reference policy"):
        reference_rewards(UMAZE, "greedy", 1)


def test_the_kitchen_expert_does_the_targets_within_d4rls_episode() -> None:
    kitchen = get_task("kitchen-mixed")
    expert = reference_rewards(kitchen, "expert", episodes=1, seed=0)[0]
    random = reference_rewards(kitchen, "random", episodes=1, seed=0)[0]
    assert expert.shape == (kitchen.episode_length,) == (280,)
    # one point on the step each target is done, then removed: four points at most
    assert set(np.unique(expert)) <= {0.0, 1.0}
    assert expert.sum() >= 3
    assert random.sum() == 0
