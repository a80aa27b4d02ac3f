"""The trained values, V(s) by TD and IQL's Q(s, a): their targets, transitions,
training, resume, refusals, ranking."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

import stp
from stp.data.episodes import Episodes
from stp.data.windows import Normalizer
from stp.models.action_value import ActionValue, PlannedActionValue
from stp.models.state_value import PlannedStatesValue, StateValue
from stp.objectives.action_value import iql_loss
from stp.objectives.state_value import td_loss
from stp.planning.config import PlannerConfig
from stp.planning.planner import STPPlanner
from stp.runs.checkpoint import CheckpointError
from stp.runs.run_dir import load_run
from stp.runs.value_file import read_value, value_path
from stp.training.run_lock import RunDirectoryError, run_lock
from stp.training.trainer import train
from stp.training.value import IQL_DISCOUNT, Transitions, return_spread_scale, train_value
from stp.training.value_config import ValueConfig

TINY = ValueConfig(steps=20, batch_size=16, hidden=16, layers=1, checkpoint_every=10)
TINY_Q = dataclasses.replace(TINY, kind="action", expectile=0.7)


class Constant(nn.Module):
    def __init__(self, value: float):
        super().__init__()
        self.value = value

    def forward(self, states):
        return torch.full(states.shape[:-1], self.value)


def test_td_target_bootstraps_except_after_a_terminal():
    states = torch.zeros(2, 3)
    rewards = torch.tensor([1.0, 1.0])
    terminals = torch.tensor([False, True])
    # V = 0 against targets 1 + 0.5 * 4 = 3 and 1 (no bootstrap): mean of 9 and 1.
    loss = td_loss(Constant(0.0), Constant(4.0), states, rewards, states, terminals, 0.5)
    assert loss.item() == pytest.approx(5.0)


def test_expectile_weights_errors_by_their_sign():
    states, terminals = torch.zeros(2, 3), torch.tensor([True, True])  # targets: the rewards
    zero = Constant(0.0)

    def loss(rewards: list[float], tau: float) -> float:
        rewards_t = torch.tensor(rewards)
        return td_loss(zero, zero, states, rewards_t, states, terminals, 0.9, tau).item()

    assert loss([1.0, 1.0], 0.9) == pytest.approx(1.8)  # V below its targets: weight tau
    assert loss([-1.0, -1.0], 0.9) == pytest.approx(0.2)  # above them: 1 - tau
    assert loss([1.0, -1.0], 0.5) == pytest.approx(1.0)  # tau = 0.5: the squared error


def constant_action_value(q: float, v: float, obs_dim: int = 3, action_dim: int = 2):
    """An ActionValue whose Q1 = Q2 = q and V = v everywhere."""
    value = ActionValue(obs_dim, action_dim, hidden=4, layers=1)
    with torch.no_grad():
        for net, out in ((value.q1, q), (value.q2, q), (value.v, v)):
            net[-1].weight.zero_()
            net[-1].bias.fill_(out)
    return value


def test_iql_loss_bootstraps_v_and_regresses_v_on_the_target_q():
    states, actions = torch.zeros(2, 3), torch.zeros(2, 2)
    rewards, terminals = torch.tensor([1.0, 1.0]), torch.tensor([False, True])
    # Online Q = 0, V = 2; target Q = 5. Q's goals: 1 + 0.5 * 2 = 2 and 1 (terminal):
    # each head's loss (4 + 1) / 2. V's error 5 - 2 = 3 > 0: weight tau, 2 * 0.7 * 9.
    online, target = constant_action_value(0.0, 2.0), constant_action_value(5.0, -7.0)
    loss = iql_loss(online, target, states, actions, rewards, states, terminals, 0.5, 0.7)
    assert loss.item() == pytest.approx(2 * 2.5 + 2 * 0.7 * 9)
    # V above the target's Q: weight 1 - tau.
    above = iql_loss(constant_action_value(0.0, 8.0), target, states, actions, rewards,
                     states, terminals, 0.5, 0.7)  # fmt: skip
    q_part = ((1 + 0.5 * 8 - 0.0) ** 2 + 1) / 2 * 2
    assert above.item() == pytest.approx(q_part + 2 * 0.3 * 9)


def test_planned_action_value_scores_the_clipped_first_action():
    value = ActionValue(3, 2, hidden=8, layers=1)

    def inverse_dynamics(first, second):
        return 3.0 * (second[..., :2] - first[..., :2])  # beyond the bounds at times

    low, high = -torch.ones(2), torch.ones(2)
    score = PlannedActionValue(value, inverse_dynamics, low, high)  # type: ignore[arg-type]
    plans = torch.randn(6, 4, 3)
    later = plans.clone()
    later[:, 2:] += 5.0  # only the first stride decides the action
    assert torch.allclose(score(plans), score(later))
    actions = torch.clamp(inverse_dynamics(plans[:, 0], plans[:, 1]), low, high)
    assert torch.allclose(score(plans), value(plans[:, 0], actions))
    assert torch.allclose(
        value(plans[:, 0], actions), torch.minimum(*value.twin(plans[:, 0], actions))
    )


def test_return_spread_scale_is_iqls():
    episodes = Episodes(
        observations=np.zeros((4, 1), np.float32),
        actions=np.zeros((4, 1), np.float32),
        rewards=np.array([10.0, 250.0, 260.0, 0.0], np.float32),
        terminals=np.zeros(4, bool),
        starts=np.array([0, 1, 3]),
        lengths=np.array([1, 2, 1]),
    )
    # Returns 10, 510 and 0: 1000 over a spread of 510.
    assert return_spread_scale(episodes, episodes.rewards.astype(np.float64)) == pytest.approx(
        1000 / 510
    )


def test_transitions_skip_timed_out_ends_and_keep_terminals():
    # Two episodes: 3 steps timed out, 2 steps ending in a terminal (penalty -100).
    episodes = Episodes(
        observations=np.arange(10, dtype=np.float32).reshape(5, 2),
        actions=np.zeros((5, 1), np.float32),
        rewards=np.ones(5, np.float32),
        terminals=np.array([False, False, False, False, True]),
        starts=np.array([0, 3]),
        lengths=np.array([3, 2]),
    )
    identity = Normalizer(np.zeros(2, np.float32), np.ones(2, np.float32))
    data = Transitions.of(episodes, identity, reward_shift=-1.0, terminal_penalty=-100.0)
    assert data.usable.tolist() == [0, 1, 3, 4]  # step 2 (timed out) has no successor
    assert data.rewards.tolist() == [0.0, 0.0, 0.0, 0.0, -100.0]
    states, _, rewards, next_states, terminals = data.sample(64, torch.Generator().manual_seed(0))
    following = states[~terminals] + 2  # each row's observation is the previous one's + 2
    assert torch.equal(next_states[~terminals], following)
    assert set(rewards[terminals].tolist()) <= {-100.0}


def test_planned_states_value_leaves_the_current_state_out():
    value = StateValue(3, hidden=8, layers=1)
    plans = torch.randn(5, 4, 3)
    moved = plans.clone()
    moved[:, 0] += 10.0  # s_k is every candidate's: it must not change the ranking
    score = PlannedStatesValue(value)
    assert torch.allclose(score(plans), score(moved))
    assert torch.allclose(score(plans), value(plans[:, 1:]).sum(dim=1))


def test_config_refuses_nonsense():
    with pytest.raises(ValueError, match="--steps >= 1"):
        ValueConfig(steps=0)
    with pytest.raises(ValueError, match="--target-decay"):
        ValueConfig(target_decay=1.0)
    with pytest.raises(ValueError, match="--expectile"):
        ValueConfig(expectile=1.0)
    assert ValueConfig().expectile == 0.5 and ValueConfig(kind="action").expectile == 0.7


@pytest.fixture
def discounted_run(tiny_config, tmp_path: Path) -> Path:
    """The tiny maze run with a discount below 1 (the maze's own is 1, which TD refuses)."""
    config = dataclasses.replace(tiny_config, discount=0.9, run_dir=tmp_path / "discounted")
    return train(config, progress=False)


@pytest.mark.parametrize("config", [TINY, TINY_Q], ids=["state", "action"])
def test_training_resumes_bitwise(discounted_run: Path, tmp_path: Path, config: ValueConfig):
    straight = tmp_path / "straight"
    shutil.copytree(discounted_run, straight)
    train_value(straight, config, progress=False)
    # Stopped after 10 steps, then continued to 20: the same weights as 20 in one go.
    half = dataclasses.replace(config, steps=10)
    train_value(discounted_run, half, progress=False)
    path = value_path(discounted_run, config.kind)
    assert path.name == f"{config.kind}_value.pt"
    assert read_value(path)["step"] == 10
    train_value(discounted_run, config, progress=False)
    resumed, once = read_value(path), read_value(value_path(straight, config.kind))
    assert resumed["step"] == once["step"] == 20
    for key, weight in once["value"].items():
        assert torch.equal(weight, resumed["value"][key]), key


def test_state_value_ranks_plans(discounted_run: Path):
    train_value(discounted_run, TINY, progress=False)
    run = load_run(discounted_run, value="state")
    assert run.state_value is not None
    space = run.task.make_env().action_space
    config = PlannerConfig(ranking="state-value", candidates=4, feasibility=False)
    planner = STPPlanner(run, config, space.low, space.high)
    observations = np.zeros((2, len(run.normalizer.mean)), np.float32)
    step = planner.act(observations)
    with torch.no_grad():
        normalised = run.normalizer.normalize(step.candidate_plans)
        expected = run.state_value(normalised[:, :, 1:]).sum(dim=-1)
    assert torch.allclose(step.candidate_scores, expected, atol=1e-5)
    assert planner.config.label().endswith("-sv-nofea")
    policy = stp.load_policy(discounted_run, candidates=4, ranking="state-value")
    policy.reset()
    assert policy.act(observations[0]).shape == space.shape


def test_action_value_ranks_plans_whatever_the_runs_discount(tiny_run: Path):
    # The maze run's gamma is 1, which TD(0) on V refuses; IQL's Q has its own 0.99.
    train_value(tiny_run, TINY_Q, progress=False)
    saved = read_value(value_path(tiny_run, "action"))
    assert saved["discount"] == IQL_DISCOUNT and saved["reward_scale"] > 0
    run = load_run(tiny_run, value="action")
    assert run.action_value is not None and run.state_value is None
    space = run.task.make_env().action_space
    config = PlannerConfig(ranking="action-value", candidates=4, feasibility=False)
    planner = STPPlanner(run, config, space.low, space.high)
    observations = np.zeros((2, len(run.normalizer.mean)), np.float32)
    step = planner.act(observations)
    low, high = torch.as_tensor(space.low), torch.as_tensor(space.high)
    with torch.no_grad():
        plans = run.normalizer.normalize(step.candidate_plans)
        first = run.networks.inverse_dynamics(
            plans[:, :, 0].flatten(0, 1), plans[:, :, 1].flatten(0, 1)
        )
        first = torch.clamp(first, low, high).view(*plans.shape[:2], -1)
        expected = run.action_value(plans[:, :, 0], first)
    assert torch.allclose(step.candidate_scores, expected, atol=1e-5)
    assert planner.config.label().endswith("-qv-nofea")
    policy = stp.load_policy(tiny_run, candidates=4, ranking="action-value")
    policy.reset()
    assert policy.act(observations[0]).shape == space.shape


def test_refusals_name_the_file_and_the_fix(discounted_run: Path, tiny_run: Path):
    with pytest.raises(CheckpointError, match="stp train-value"):
        load_run(discounted_run, value="state")  # none trained yet
    with pytest.raises(CheckpointError, match=r"stp train-value .* --kind action"):
        load_run(discounted_run, value="action")
    with pytest.raises(ValueError, match="discount below 1"):
        train_value(tiny_run, TINY, progress=False)  # the maze's gamma = 1
    train_value(discounted_run, dataclasses.replace(TINY, steps=10), progress=False)
    path = value_path(discounted_run)
    payload = torch.load(path, weights_only=True)
    payload["config"]["steps"] = 20  # as if killed at step 10 of 20
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match="stopped at step 10 of 20"):
        load_run(discounted_run, value="state")
    del payload["config"]["expectile"]  # a file from before the setting: its default
    payload["config"]["steps"] = 10
    torch.save(payload, path)
    train_value(discounted_run, dataclasses.replace(TINY, steps=10), progress=False)
    # How often it writes is not what it is: kept, not refused.
    more_often = dataclasses.replace(TINY, steps=10, checkpoint_every=3)
    train_value(discounted_run, more_often, progress=False)
    with pytest.raises(CheckpointError, match="other expectile"):
        train_value(discounted_run, dataclasses.replace(TINY, expectile=0.9), progress=False)
    with pytest.raises(CheckpointError, match="other lr"):
        train_value(discounted_run, dataclasses.replace(TINY, lr=1e-3), progress=False)
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=f"{path}: not a readable state value"):
        load_run(discounted_run, value="state")
    # Ranking with the critic never reads the file.
    assert load_run(discounted_run).state_value is None


def test_a_finished_value_is_kept_while_the_run_is_locked(discounted_run: Path):
    out = train_value(discounted_run, TINY, progress=False)
    with run_lock(discounted_run):  # another process training or evaluating the run
        assert train_value(discounted_run, TINY, progress=False) == out
        with pytest.raises(RunDirectoryError, match="another stp process"):
            train_value(discounted_run, dataclasses.replace(TINY, steps=30), progress=False)


def test_an_evaluation_records_the_value_that_ranked_it(discounted_run: Path):
    from stp.evaluation.evaluate import evaluate_run

    train_value(discounted_run, TINY, progress=False)
    planner = PlannerConfig(ranking="state-value", candidates=2, feasibility=False)
    _, out = evaluate_run(discounted_run, planner, episodes=1, progress=False, plot=False)
    recorded = json.loads(out.read_text())["state_value"]
    assert recorded["trained_steps"] == 20 and recorded["expectile"] == TINY.expectile
    assert "checkpoint_every" not in recorded  # how often it was written is not what it is
    train_value(discounted_run, TINY_Q, progress=False)
    planner = PlannerConfig(ranking="action-value", candidates=2, feasibility=False)
    _, out = evaluate_run(discounted_run, planner, episodes=1, progress=False, plot=False)
    recorded = json.loads(out.read_text())
    assert recorded["action_value"]["kind"] == "action" and "state_value" not in recorded
    _, out = evaluate_run(discounted_run, PlannerConfig(), episodes=1, progress=False, plot=False)
    assert {"state_value", "action_value"}.isdisjoint(json.loads(out.read_text()))
