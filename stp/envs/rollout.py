"""Episodes of a batched policy in many environments at once (one policy call per step).

Any object with `act(observations (n, obs_dim), rows) -> step` (where `step.actions` is
(n, act_dim)) can be rolled out: the STP planner, or a baseline policy, so that every
method is scored by the same loop and the same episode seeds. Once an episode has
terminated (an AntMaze arrival, a fallen hopper) the policy is asked for the others only:
`rows` says which of the batch's environments the n observations are (None: all of
them, in order), so a policy that keeps state per environment (the planner's previous
plans and noise streams) keeps it straight, and a stateless one ignores it. The loop
takes an environment factory, not a task, so data generators can use it as well as
evaluation.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from tqdm import tqdm


class BatchedPolicy(Protocol):
    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> Any: ...


# (index of the first episode of the batch, action space) -> a fresh policy for the batch
PolicyFactory = Callable[[int, gym.spaces.Box], BatchedPolicy]
EnvFactory = Callable[[], gym.Env]  # a fresh environment, truncated at the episode length


def box_action_space(env: gym.Env) -> gym.spaces.Box:
    """`env`'s action space, refused unless continuous: the planner's actions are vectors."""
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise TypeError(f"expected a continuous (Box) action space, got {space}")
    return space


def action_bounds(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """The low and high corners of `env`'s continuous (Box) action space, to clip to."""
    space = box_action_space(env)
    return space.low, space.high


@dataclass
class EpisodeRecording:
    """What a video of one episode needs: MuJoCo's state and the chosen plan at each step."""

    seed: int  # the episode's reset seed (a fresh env reset with it has the same scene)
    qpos: list[np.ndarray] = field(default_factory=list)  # (nq,) per step, the start first
    qvel: list[np.ndarray] = field(default_factory=list)
    plans: list[np.ndarray | None] = field(default_factory=list)  # (H, obs_dim) or None


@dataclass
class RolloutResult:
    rewards: np.ndarray  # (episodes, T) reward of every step (0 after a termination)
    successes: np.ndarray  # (episodes,) bool: the env reported info["success"] at some step
    paths: np.ndarray  # (episodes, T + 1, obs_dim) visited states
    # step -> the first batch's policy output, at recorded steps where no episode had ended
    recorded: dict[int, Any] = field(default_factory=dict)
    policy_seconds: float = 0.0  # wall time spent in the policy
    policy_calls: int = 0  # policy calls (one per environment step per batch)
    policy_actions: int = 0  # actions asked for: environments in each call, summed
    recordings: list[EpisodeRecording] = field(default_factory=list)  # the first episodes'

    @property
    def returns(self) -> np.ndarray:
        """(episodes,) the plain sum of rewards of each episode."""
        return self.rewards.sum(axis=1)


def rollout(
    make_env: EnvFactory,
    episode_length: int,
    make_policy: PolicyFactory,
    episodes: int,
    seed: int = 0,
    parallel: int = 50,
    record_steps: tuple[int, ...] = (),
    progress: bool = True,
    desc: str = "evaluate",
    record_episodes: int = 0,
) -> RolloutResult:
    """Run `episodes` episodes, `parallel` at a time; episode i is reset with seed + i.

    The first `record_episodes` (of the first batch, so at most `parallel`) keep MuJoCo's
    state and the selected plan at every step, for videos.
    """
    if record_episodes > min(parallel, episodes):
        raise ValueError(
            f"need --video <= --parallel and --episodes ({min(parallel, episodes)}), got "
            f"{record_episodes}"
        )
    recordings = [EpisodeRecording(seed + i) for i in range(record_episodes)]
    rewards = np.zeros((episodes, episode_length))
    successes = np.zeros(episodes, dtype=bool)
    paths: list[np.ndarray] = []
    recorded: dict[int, Any] = {}
    seconds, calls, actions_asked = 0.0, 0, 0
    bar = tqdm(
        total=episodes * episode_length,
        desc=desc,
        disable=not progress,
        unit="step",
    )
    for first in range(0, episodes, parallel):
        ids = list(range(first, min(first + parallel, episodes)))
        envs: list[Any] = [make_env() for _ in ids]
        try:  # the batch's environments are closed even when the policy or a step fails
            space = box_action_space(envs[0])
            policy = make_policy(first, space)
            obs = np.stack([env.reset(seed=seed + i)[0] for env, i in zip(envs, ids, strict=True)])
            action_dim = space.shape[0]
            path = [obs]
            for step in range(episode_length):
                running = np.array([not isinstance(env, _Finished) for env in envs])
                tick = time.perf_counter()
                if running.all():
                    decision = policy.act(obs)
                    actions = decision.actions
                else:  # ask only for the episodes still running; the others' actions are unused
                    rows = np.flatnonzero(running)
                    decision = policy.act(obs[rows], rows)
                    chosen = np.asarray(decision.actions)
                    actions = np.zeros((len(envs), action_dim), dtype=chosen.dtype)
                    actions[rows] = chosen
                seconds += time.perf_counter() - tick
                calls += 1
                actions_asked += int(running.sum())
                if first == 0 and step in record_steps and running.all():
                    recorded[step] = decision
                if first == 0:
                    for j, recording in enumerate(recordings):
                        if running[j]:
                            row = j if running.all() else int(np.searchsorted(rows, j))
                            _record_step(recording, envs[j], decision, row)
                next_obs = []
                for j, env in enumerate(envs):
                    o, reward, terminated, _, info = env.step(actions[j])
                    rewards[ids[j], step] = reward
                    successes[ids[j]] |= bool(info.get("success", False))
                    next_obs.append(o)
                    # Every env has the same time limit; a terminated one (e.g. a fallen
                    # hopper) stops collecting reward but keeps stepping harmlessly.
                    if terminated and not isinstance(env, _Finished):
                        envs[j] = _Finished(o, env)
                obs = np.stack(next_obs)
                path.append(obs)
                bar.update(len(ids))
                if all(isinstance(env, _Finished) for env in envs):
                    # All fell: nothing more to earn. Hold the last states to the time limit.
                    remaining = episode_length - step - 1
                    path.extend([obs] * remaining)
                    bar.update(len(ids) * remaining)
                    break
            for j, recording in enumerate(recordings if first == 0 else []):
                if not isinstance(envs[j], _Finished):  # the state the last action led to
                    _record_step(recording, envs[j], None, 0)
        finally:
            for env in envs:
                env.close()
        paths.append(np.stack(path, axis=1))
    bar.close()
    return RolloutResult(
        rewards,
        successes,
        np.concatenate(paths),
        recorded,
        seconds,
        calls,
        actions_asked,
        recordings,
    )


def _record_step(recording: EpisodeRecording, env: gym.Env, decision: Any, row: int) -> None:
    data = getattr(env.unwrapped, "data", None)
    if data is None or not hasattr(data, "qpos"):
        raise ValueError(
            f"videos need a MuJoCo environment; {env.unwrapped.__class__.__name__} is not one"
        )
    recording.qpos.append(np.array(data.qpos))
    recording.qvel.append(np.array(data.qvel))
    candidates = getattr(decision, "candidates", None)  # the planner's; baselines have none
    recording.plans.append(None if candidates is None else candidates[row, decision.best[row]])


class _Finished:
    """Stands in for an environment whose episode terminated: frozen, no more reward."""

    def __init__(self, last_obs: np.ndarray, env: gym.Env):
        self.last_obs, self.env = last_obs, env

    def step(self, action: np.ndarray) -> tuple:
        return self.last_obs, 0.0, True, False, {"success": False}

    def close(self) -> None:
        self.env.close()
