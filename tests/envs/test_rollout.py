"""The batched rollout loop with fake policies in real maze2d and hopper environments."""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import pytest

from stp.envs.maze import D4RL_GOAL_RADIUS, MAZE_LAYOUTS
from stp.envs.rollout import action_bounds, rollout
from stp.tasks import TaskSpec, get_task

MAZE = get_task("maze2d-umaze")
HOPPER = get_task("hopper-medium")
GOAL = MAZE_LAYOUTS["umaze"].goal_xy
VISIT_STEPS = 150  # the "visit" rule heads for the goal this long, then walks away


@dataclass
class Step:
    actions: np.ndarray


@dataclass
class FakePolicy:
    """Acts with `rule(observations)`; logs what it saw."""

    rule: str
    high: np.ndarray
    seen: list[np.ndarray] = field(default_factory=list)
    rows: list[np.ndarray | None] = field(default_factory=list)

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> Step:
        self.seen.append(observations.copy())
        self.rows.append(rows)
        if self.rule == "zero":
            actions = np.zeros((len(observations), len(self.high)))
        elif self.rule == "max":
            actions = np.tile(self.high, (len(observations), 1))
        elif self.rule == "visit" and len(self.seen) > VISIT_STEPS:  # leave the goal: +x
            actions = np.tile([1.0, 0.0], (len(observations), 1))
        else:  # "goal": a damped pull towards the maze goal, a fixed function of obs
            pull = 5.0 * (GOAL - observations[:, :2]) - observations[:, 2:]
            actions = np.clip(pull, -self.high, self.high)
        return Step(actions.astype(np.float32))


@dataclass
class Factory:
    """A policy factory that logs its calls and the policies it made."""

    rule: str
    firsts: list[int] = field(default_factory=list)
    spaces: list[gym.spaces.Box] = field(default_factory=list)
    policies: list[FakePolicy] = field(default_factory=list)

    def __call__(self, first: int, action_space: gym.spaces.Box) -> FakePolicy:
        self.firsts.append(first)
        self.spaces.append(action_space)
        policy = FakePolicy(self.rule, np.asarray(action_space.high, dtype=np.float64))
        self.policies.append(policy)
        return policy

    @property
    def acts(self) -> int:
        return sum(len(p.seen) for p in self.policies)


def _run(task: TaskSpec, rule: str, episodes: int, parallel: int, seed: int = 0, **kw):
    factory = Factory(rule)
    result = rollout(
        task.make_env,
        task.episode_length,
        factory,
        episodes,
        seed=seed,
        parallel=parallel,
        progress=False,
        **kw,
    )
    return result, factory


def test_maze_shapes_batches_and_calls() -> None:
    result, factory = _run(MAZE, "goal", episodes=5, parallel=2, record_steps=(0, 7))
    assert result.returns.shape == (5,)
    assert result.successes.shape == (5,) and result.successes.dtype == bool
    assert result.paths.shape == (5, MAZE.episode_length + 1, 4)
    # One fresh policy per batch of `parallel` episodes, told the index of its first.
    assert factory.firsts == [0, 2, 4]
    assert all(space.shape == (2,) for space in factory.spaces)
    assert [p.seen[0].shape for p in factory.policies] == [(2, 4), (2, 4), (1, 4)]
    # One policy call per environment step per batch; the maze never terminates.
    assert [len(p.seen) for p in factory.policies] == [MAZE.episode_length] * 3
    assert result.policy_calls == 3 * MAZE.episode_length == factory.acts
    assert result.policy_seconds > 0.0
    # The policy saw exactly the states the path records (all but the last).
    seen = np.concatenate([np.stack(p.seen, axis=1) for p in factory.policies])
    np.testing.assert_array_equal(seen, result.paths[:, :-1])
    # Recorded decisions come from the first batch only, at the requested steps.
    assert sorted(result.recorded) == [0, 7]
    assert result.recorded[0].actions.shape == (2, 2)


def test_maze_starts_from_seed_plus_index() -> None:
    result, _ = _run(MAZE, "zero", episodes=3, parallel=3, seed=11)
    env = MAZE.make_env()
    try:
        for i in range(3):
            start, _ = env.reset(seed=11 + i)
            np.testing.assert_array_equal(result.paths[i, 0], start)
    finally:
        env.close()
    # Different seeds give different starts.
    assert len({tuple(p) for p in result.paths[:, 0]}) == 3


def test_maze_results_do_not_depend_on_parallel() -> None:
    wide, _ = _run(MAZE, "goal", episodes=4, parallel=4)
    narrow, _ = _run(MAZE, "goal", episodes=4, parallel=2)
    uneven, _ = _run(MAZE, "goal", episodes=4, parallel=3)
    for other in (narrow, uneven):
        np.testing.assert_array_equal(other.returns, wide.returns)
        np.testing.assert_array_equal(other.successes, wide.successes)
        np.testing.assert_array_equal(other.paths, wide.paths)
    assert wide.policy_calls == MAZE.episode_length
    assert narrow.policy_calls == uneven.policy_calls == 2 * MAZE.episode_length


def test_maze_episode_depends_only_on_its_seed() -> None:
    base, _ = _run(MAZE, "goal", episodes=4, parallel=4, seed=0)
    shifted, _ = _run(MAZE, "goal", episodes=2, parallel=2, seed=2)
    np.testing.assert_array_equal(shifted.returns, base.returns[2:])
    np.testing.assert_array_equal(shifted.paths, base.paths[2:])


# Episode seeds 152..155 start in U-Maze's top corridor, the goal's row (D4RL's starts).
CORRIDOR_SEED = 152


def test_maze_returns_and_successes_per_episode() -> None:
    result, _ = _run(MAZE, "goal", episodes=4, parallel=4, seed=CORRIDOR_SEED)
    starts = MAZE_LAYOUTS["umaze"].xy_to_cell(result.paths[:, 0, :2])
    assert (starts[:, 0] == MAZE_LAYOUTS["umaze"].goal_cell[0]).all()
    # Maze2d reward: 1 per step that ends within the goal radius.
    near = np.linalg.norm(result.paths[:, 1:, :2] - GOAL, axis=-1) <= D4RL_GOAL_RADIUS
    np.testing.assert_array_equal(result.returns, near.sum(axis=1))
    np.testing.assert_array_equal(result.successes, near.any(axis=1))
    # From the goal's corridor the pull reaches the goal and stays.
    assert result.successes.all()
    assert (result.returns > 100).all()
    assert len(set(result.returns)) > 1  # each episode keeps its own return
    # Success is "reached the goal at some step", not "is at the goal at the end".
    visit, _ = _run(MAZE, "visit", episodes=4, parallel=4, seed=CORRIDOR_SEED)
    assert visit.successes.all()
    assert (visit.returns < result.returns).all()
    final = np.linalg.norm(visit.paths[:, -1, :2] - GOAL, axis=-1)
    assert (final > 2 * D4RL_GOAL_RADIUS).all()
    idle, _ = _run(MAZE, "zero", episodes=2, parallel=2, seed=1)  # starts off the goal cell
    np.testing.assert_array_equal(idle.returns, [0.0, 0.0])
    assert not idle.successes.any()


def _hopper_by_hand(seed: int) -> tuple[float, np.ndarray, int]:
    """(return, last state, steps taken) of one max-action hopper episode."""
    env = HOPPER.make_env()
    try:
        env.reset(seed=seed)
        total, high = 0.0, env.action_space.high
        for step in range(HOPPER.episode_length):
            obs, reward, terminated, truncated, _ = env.step(high)
            total += reward
            if terminated or truncated:
                return total, obs, step + 1
    finally:
        env.close()
    raise AssertionError("the max-action hopper did not fall")


def test_hopper_stops_once_all_fell_and_holds_last_state() -> None:
    result, factory = _run(HOPPER, "max", episodes=2, parallel=2, seed=0)
    by_hand = [_hopper_by_hand(seed) for seed in (0, 1)]
    taken = [steps for _, _, steps in by_hand]
    assert max(taken) < 100  # a max-action hopper falls fast
    # The loop stops on the step the last hopper fell, not at the 1000-step limit.
    assert result.policy_calls == factory.acts == max(taken)
    assert result.paths.shape == (2, HOPPER.episode_length + 1, 11)
    for i, (total, last, steps) in enumerate(by_hand):
        # No reward after the fall, and the fallen state is held to the time limit.
        np.testing.assert_allclose(result.returns[i], total, rtol=1e-12)
        np.testing.assert_array_equal(result.paths[i, steps], last)
        np.testing.assert_array_equal(
            result.paths[i, steps:], np.broadcast_to(last, result.paths[i, steps:].shape)
        )
        assert not np.array_equal(result.paths[i, steps - 1], last)
    assert not result.successes.any()


def test_hopper_fallen_env_does_not_stop_the_others() -> None:
    # One batch of one hopper each: the same episodes, stepped alone.
    together, _ = _run(HOPPER, "max", episodes=2, parallel=2, seed=0)
    alone, _ = _run(HOPPER, "max", episodes=2, parallel=1, seed=0)
    np.testing.assert_array_equal(together.returns, alone.returns)
    np.testing.assert_array_equal(together.paths, alone.paths)
    # The two seeds fall on different steps, so one env sat out while the other ran.
    steps = [_hopper_by_hand(seed)[2] for seed in (0, 1)]
    assert steps[0] != steps[1]
    assert alone.policy_calls == sum(steps)


def test_a_fallen_hopper_is_no_longer_planned_for_and_the_other_is_named_by_its_row() -> None:
    result, factory = _run(HOPPER, "max", episodes=2, parallel=2, seed=0)
    steps = [_hopper_by_hand(seed)[2] for seed in (0, 1)]
    first_down, last = int(np.argmin(steps)), int(np.argmax(steps))
    policy = factory.policies[0]
    # Both until the first fall; then only the other one, named by its row in the batch.
    calls = list(zip(policy.seen, policy.rows, strict=True))
    assert [len(o) for o, r in calls if r is None] == [2] * min(steps)
    later = [(o, r) for o, r in calls if r is not None]
    assert len(later) == max(steps) - min(steps)
    assert all(len(o) == 1 and r.tolist() == [last] for o, r in later)
    assert result.policy_actions == sum(steps)
    assert first_down != last


class FallsAtOnceIfOdd(gym.Env):
    """Falls on its first step when reset with an odd seed; otherwise runs to the limit."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))
    closed = 0

    def reset(self, *, seed=None, options=None):
        self.falls = bool(seed % 2)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), 1.0, self.falls, False, {}

    def close(self):
        FallsAtOnceIfOdd.closed += 1


def test_an_early_fall_beside_a_long_episode_is_wrapped_and_closed_once() -> None:
    # 1500 steps after the fall: a fallen env must not be re-wrapped at every step (its
    # close() would then recurse past Python's limit of 1000 frames).
    FallsAtOnceIfOdd.closed = 0
    length = 1500
    result = rollout(FallsAtOnceIfOdd, length, Factory("zero"), 2, seed=0, progress=False)
    np.testing.assert_array_equal(result.returns, [length, 1.0])
    assert FallsAtOnceIfOdd.closed == 2


def test_action_bounds_are_the_box_corners_and_refuse_other_spaces() -> None:
    env = get_task("maze2d-umaze").make_env()
    low, high = action_bounds(env)
    env.close()
    np.testing.assert_array_equal(low, [-1.0, -1.0])
    np.testing.assert_array_equal(high, [1.0, 1.0])
    discrete = gym.make("CartPole-v1")
    with pytest.raises(TypeError, match="continuous"):
        action_bounds(discrete)
    discrete.close()


def test_rollout_refuses_a_discrete_action_space_before_building_the_policy() -> None:
    built: list[int] = []

    def factory(first: int, space: gym.spaces.Box) -> FakePolicy:
        built.append(first)
        return FakePolicy("zero", space.high)

    with pytest.raises(TypeError, match="continuous"):
        rollout(lambda: gym.make("CartPole-v1"), 10, factory, 1, progress=False)
    assert built == []


@pytest.mark.parametrize("fails_in", ["make_policy", "act"])
def test_a_failing_policy_still_closes_the_batch_environments(fails_in: str) -> None:
    FallsAtOnceIfOdd.closed = 0

    class Broken:
        def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> Step:
            raise RuntimeError("policy failed")

    def factory(first: int, space: gym.spaces.Box) -> Broken:
        if fails_in == "make_policy":
            raise RuntimeError("policy failed")
        return Broken()

    with pytest.raises(RuntimeError, match="policy failed"):
        rollout(FallsAtOnceIfOdd, 5, factory, 3, parallel=3, progress=False)
    assert FallsAtOnceIfOdd.closed == 3
