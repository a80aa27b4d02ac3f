"""A trained run as a policy for the user's own loop: reset, act, and the plan behind it.

    policy = load_policy("runs/maze2d-umaze-cpu-seed0")
    observation, _ = env.reset(seed=0)
    policy.reset()
    action = policy.act(observation)   # policy.last_plan: the plan it came from

The policy is the planner `stp evaluate` runs (same options, same checks): an episode
played with it from `env.reset(seed=i)` and `noise_seed=i` is `stp evaluate`'s episode i.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from stp.envs.rollout import action_bounds
from stp.planning.config import PlannerConfig
from stp.planning.planner import PlanStep, STPPlanner
from stp.runs.run_dir import TrainedRun, load_run


class STPPolicy:
    """Plans for one environment (`act`) or a batch of them (`act_batch`)."""

    def __init__(
        self,
        run: TrainedRun,
        config: PlannerConfig,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ):
        self.run = run
        self.planner = STPPlanner(run, config.resolve(run.task), action_low, action_high)
        self.last_step: PlanStep | None = None  # every candidate, score and choice
        self._environments: int | None = None  # batch size since the last reset
        self._single = False  # the last call was act(), not act_batch()

    @property
    def config(self) -> PlannerConfig:
        return self.planner.config

    @property
    def last_plan(self) -> np.ndarray | None:
        """The selected plan(s) behind the last action(s), in the environment's units:
        (H, obs_dim) after `act`, (N, H, obs_dim) after `act_batch`; None before."""
        if self.last_step is None:
            return None
        step = self.last_step
        plans = step.candidates[np.arange(len(step.best)), step.best]
        return plans[0] if self._single else plans

    def reset(self) -> None:
        """Start new episodes: forget the previous plans the warm start reuses."""
        self.planner.reset()
        self.last_step, self._environments = None, None

    def act(self, observation: np.ndarray) -> np.ndarray:
        """One observation (obs_dim,) -> one action (act_dim,) in the action space's units."""
        observation = np.asarray(observation, dtype=np.float32)
        if observation.ndim != 1:
            raise ValueError(
                f"act() takes one observation of shape (obs_dim,), got {observation.shape}; "
                "use act_batch() for several environments"
            )
        actions = self._plan(observation[None])
        self._single = True
        return actions[0]

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        """Observations (N, obs_dim) of N environments -> actions (N, act_dim)."""
        observations = np.asarray(observations, dtype=np.float32)
        if observations.ndim != 2:
            raise ValueError(f"act_batch() takes (N, obs_dim), got {observations.shape}")
        actions = self._plan(observations)
        self._single = False
        return actions

    def _plan(self, observations: np.ndarray) -> np.ndarray:
        expected = len(self.run.normalizer.mean)
        if observations.shape[1] != expected:
            raise ValueError(
                f"observations have {observations.shape[1]} dims, this run was trained on "
                f"{expected} ({self.run.task.name})"
            )
        if self._environments not in (None, len(observations)):
            raise ValueError(
                f"planned for {self._environments} environment(s) since the last reset(), "
                f"now {len(observations)}; call reset() when the batch changes"
            )
        self._environments = len(observations)
        self.last_step = self.planner.act(observations)
        return self.last_step.actions


def load_policy(
    run_dir: str | os.PathLike[str],
    device: str | torch.device = "cpu",
    sampling_steps: int | None = None,
    candidates: int | None = None,
    action_low: np.ndarray | None = None,
    action_high: np.ndarray | None = None,
    **planner_options: Any,
) -> STPPolicy:
    """The policy of the trained run in `run_dir`.

    K (`sampling_steps`) and C (`candidates`) default to the task's; other PlannerConfig
    fields (`warm_start`, `feasibility`, `noise_seed`, ...) pass through `planner_options`.
    Actions are clipped to `action_low` / `action_high`, by default the action space of
    the run's task environment.
    """
    config = PlannerConfig(sampling_steps=sampling_steps, candidates=candidates, **planner_options)
    run = load_run(Path(run_dir), device, value=config.value_kind)
    if action_low is None or action_high is None:
        env = run.task.make_env()
        low, high = action_bounds(env)
        env.close()
        action_low = low if action_low is None else action_low
        action_high = high if action_high is None else action_high
    return STPPolicy(run, config, np.asarray(action_low), np.asarray(action_high))
