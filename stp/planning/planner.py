"""Algorithm 1's planning step, batched over environments and candidates.

For N environments at once: sample C candidate plans each (one network call per
shortcut step for all N x C plans), score them with the critic (or, with
`ranking="state-value"`, the sum of V(s) over the planned states; with
`ranking="action-value"`, IQL's Q of the plan's first action) minus lambda_fea times
the feasibility penalty, keep the best plan per environment and read the action off its
first stride with the inverse dynamics model (with `top_actions` N > 1, the mean of the N
best plans' actions). The best plan warm-starts the next step. By default it is reused
as it is (the paper does not shift it); token 0 is replaced by the new state.
`warm_start_shift` moves it one environment step on first: its tokens are M steps apart,
so each token moves 1/M of the way to the next (a whole token, which is exact, when
M = 1; linear interpolation otherwise; the last token is held).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from stp.envs.layouts import task_layout
from stp.models.action_value import ActionValue, PlannedActionValue
from stp.models.state_value import PlannedStatesValue
from stp.planning.compiled import CompiledShortcut
from stp.planning.config import PlannerConfig
from stp.planning.feasibility import feasibility_penalty
from stp.planning.sampler import GroupedShortcut, sample_plans, warm_start
from stp.runs.run_dir import TrainedRun
from stp.runs.value_file import train_hint
from stp.tasks import FeasibilityMode


def shift_one_step(plans: torch.Tensor, stride: int) -> torch.Tensor:
    """(B, H, D) plans with tokens `stride` steps apart -> the same plans one step later."""
    following = torch.cat([plans[:, 1:], plans[:, -1:]], dim=1)  # last token held
    return plans + (following - plans) / stride


@dataclass
class PlanStep:
    """What one planning step decided, for N environments (unnormalised states).

    Only the actions are copied to the host at every step; the candidates, scores and
    choices stay on the planner's device until read (plots read a few steps' only).
    """

    actions: np.ndarray  # (N, act_dim)
    candidate_plans: torch.Tensor  # (N, C, H, obs_dim) on the planner's device
    candidate_scores: torch.Tensor  # (N, C)
    chosen: torch.Tensor  # (N,)
    feasible: np.ndarray | None = None  # (N, C) bool: Psi = 0 (None without a wall penalty)

    @cached_property
    def candidates(self) -> np.ndarray:
        """(N, C, H, obs_dim) every candidate plan."""
        return self.candidate_plans.cpu().numpy()

    @cached_property
    def scores(self) -> np.ndarray:
        """(N, C) critic value minus the weighted wall penalty."""
        return self.candidate_scores.cpu().numpy()

    @cached_property
    def best(self) -> np.ndarray:
        """(N,) index of the selected candidate."""
        return self.chosen.cpu().numpy()


class STPPlanner:
    """Algorithm 1's planning step over a trained run; one noise stream per environment."""

    def __init__(
        self,
        run: TrainedRun,
        config: PlannerConfig,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ):
        config = config.resolve(run.task)
        self.run = run
        self.config = config
        self.steps: int = config.sampling_steps  # type: ignore[assignment]
        self.candidates: int = config.candidates  # type: ignore[assignment]
        self.feasibility_mode: FeasibilityMode = config.feasibility_mode  # type: ignore[assignment]
        self.top_actions: int = config.top_actions  # type: ignore[assignment]
        self.model: GroupedShortcut = run.networks.sampling_model
        # Where the run's networks are (load_run's device): noise and plans are made there.
        self.device = next(run.networks.parameters()).device
        self.action_low = torch.as_tensor(action_low, dtype=torch.float32, device=self.device)
        self.action_high = torch.as_tensor(action_high, dtype=torch.float32, device=self.device)
        self.score = self._plan_score(run, config)
        if config.compile:
            self.model = CompiledShortcut(self.model)
        smallest = (1.0 - config.warm_start_t if config.warm_start else 1.0) / self.steps
        if run.step_conditioned and smallest < run.min_trained_step:
            print(
                f"note: K={self.steps} takes steps of d={smallest:.4g}, below the smallest "
                f"step size this run was trained on ({run.min_trained_step:.4g}); those "
                "steps are taken as flow-matching (d = 0) Euler steps",
                file=sys.stderr,
            )
        layout = task_layout(run.task)
        self.layout = layout if config.feasibility else None
        # One noise stream per environment (seeded noise_seed + j), so an episode's
        # result does not depend on which other episodes share its batch.
        self.generators: list[torch.Generator] = []
        self.previous: torch.Tensor | None = None  # (N, H, D) selected plans, normalised
        # Decisions scored with the wall penalty, and those where no candidate was feasible.
        self.decisions = 0
        self.decisions_without_feasible = 0

    def _plan_score(self, run: TrainedRun, config: PlannerConfig) -> torch.nn.Module:
        """What `config.ranking` scores normalised plans (..., H, D) with."""
        kind = config.value_kind
        if kind is None:
            return run.networks.critic
        trained = run.state_value if kind == "state" else run.action_value
        if trained is None:
            raise ValueError(
                f"ranking={config.ranking!r} needs the run's {kind} value: train it with "
                f"`{train_hint(Path('RUN_DIR'), kind)}`, then load the run with "
                f"load_run(..., value={kind!r})"
            )
        if isinstance(trained, ActionValue):
            inverse = run.networks.inverse_dynamics
            return PlannedActionValue(trained, inverse, self.action_low, self.action_high)
        return PlannedStatesValue(trained)

    def reset(self) -> None:
        """Forget the previous plans (new episodes start from noise)."""
        self.previous = None

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> PlanStep:
        """observations (n, obs_dim) -> actions and the plans behind them.

        `rows` says which of the batch's environments the observations are (default: all,
        in order); each keeps its own noise stream and previous plan, so planning only
        the episodes still running changes nothing for them. The first call after a
        reset covers every environment.
        """
        with torch.inference_mode():
            n, c, h = len(observations), self.candidates, self.run.horizon
            if rows is None:
                index = torch.arange(n, device=self.device)
            else:
                if self.previous is None:
                    raise ValueError("the first act() after a reset must plan every environment")
                index = torch.as_tensor(rows, dtype=torch.long, device=self.device)
            observations_t = torch.as_tensor(observations, dtype=torch.float32, device=self.device)
            state = self.run.normalizer.normalize(observations_t)
            while len(self.generators) < n:
                seed = self.config.noise_seed + len(self.generators)
                self.generators.append(torch.Generator(device=self.device).manual_seed(seed))
            noise = torch.cat(
                [
                    torch.randn(
                        (c, h, state.shape[1]), generator=self.generators[i], device=self.device
                    )
                    for i in index.tolist()
                ]
            )  # (n*C, H, D)
            if self.config.noise_scale != 1.0:
                noise = noise * self.config.noise_scale
            coordinates = self.run.plan_coordinates
            if self.config.warm_start and self.previous is not None:
                previous = self.previous[index]
                if self.config.warm_start_shift:
                    previous = shift_one_step(previous, self.run.stride)
                previous = coordinates.to_flow(previous, origin=state)  # moves from today's s_k
                shape = noise.shape
                x_start = warm_start(
                    previous[:, None], noise.view(n, c, *shape[1:]), self.config.warm_start_t
                ).view(shape)
                t_start = self.config.warm_start_t
            else:
                x_start, t_start = noise, 0.0
            plans = sample_plans(
                self.model,
                state,  # one row per environment: its C candidates share it
                x_start,
                self.steps,
                t_start,
                self.run.step_conditioned,
                min_trained_step=self.run.min_trained_step,
            )
            plans = coordinates.from_flow(plans)
            scores = self.score(plans).view(n, c)
            plans_raw = self.run.normalizer.unnormalize(plans).view(n, c, h, -1)
            feasible = None
            if self.layout is not None:
                # The wall map is checked in numpy: the one copy back besides the actions.
                xy = plans_raw[..., :2].cpu().numpy()
                penalty = feasibility_penalty(self.layout, xy, self.feasibility_mode)
                feasible = penalty == 0
                self.decisions += n
                self.decisions_without_feasible += int((~feasible.any(axis=1)).sum())
                scores = scores - self.config.feasibility_weight * torch.as_tensor(
                    penalty, dtype=scores.dtype, device=self.device
                )
            best = scores.argmax(dim=1)  # (N,)
            chosen = plans.view(n, c, h, -1)[torch.arange(n, device=self.device), best]  # (N, H, D)
            # The executed action: the mean of the top candidates' (the best plan's alone
            # when top_actions is 1); the warm start keeps the best plan either way.
            if self.top_actions == 1:
                top = best[:, None]
            else:
                top = scores.topk(min(self.top_actions, c), dim=1).indices
            acting = plans.view(n, c, h, -1)[torch.arange(n, device=self.device)[:, None], top]
            first, second = acting[:, :, 0].flatten(0, 1), acting[:, :, 1].flatten(0, 1)
            actions = self.run.networks.inverse_dynamics(first, second)
            actions = actions.view(n, top.shape[1], -1).mean(dim=1)
            actions = torch.clamp(actions, self.action_low, self.action_high)
            if rows is None:
                self.previous = chosen
            else:
                assert self.previous is not None
                self.previous[index] = chosen
            return PlanStep(
                actions=actions.cpu().numpy().astype(np.float64),
                candidate_plans=plans_raw,
                candidate_scores=scores,
                chosen=best,
                feasible=feasible,
            )
