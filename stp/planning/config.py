"""The planner's settings, apart from the planner: the CLI parses them without torch."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

from stp.runs.config import ValueKind
from stp.tasks import FeasibilityMode, TaskSpec

# K beyond this is a typo, not a setting: it is K network calls per decision.
MAX_SAMPLING_STEPS = 1000


@dataclass
class PlannerConfig:
    sampling_steps: int | None = None  # K; default: the task's (3, or 2 for AntMaze)
    candidates: int | None = None  # C; default: the task's (30)
    warm_start: bool = True  # warm-start from the previous selected plan
    warm_start_t: float = 0.3  # signal level of the warm start
    # Move the previous plan one environment step on before the warm start (1/M of a
    # token; exact when M = 1). Default: the task's (on for locomotion, where M = 1).
    warm_start_shift: bool | None = None
    feasibility: bool = True  # subtract the wall penalty (mazes only)
    feasibility_weight: float = 5.0  # lambda_fea
    # Psi: "any" = 1 if the plan's path (agent radius included) touches a wall, the paper's
    # "should not be selected"; "prefix" = the same, and among plans that all touch, the
    # one that stays clear longest wins; "count" = plan tokens inside walls. Default: the
    # task's.
    feasibility_mode: FeasibilityMode | None = None
    # Standard deviation of the sampling noise x_0 (the paper's: 1). Below 1 the plans
    # gather nearer the data's most likely futures, away from the behaviour's exploration.
    noise_scale: float = 1.0
    # Execute the mean of the inverse-dynamics actions of the N best-scored candidates
    # (the paper's: 1, the best plan's action); the next warm start is still the best
    # plan. Default: the task's (10 for locomotion, 1 elsewhere).
    top_actions: int | None = None
    # What scores the candidates: "critic", the plan critic V(x) (the paper's);
    # "state-value", the sum of V(s) over the planned states, V learnt by TD(0) with
    # `stp train-value RUN_DIR` first (Diffusion Veteran's locomotion ranking); or
    # "action-value", Q(s_k, a_k) of the action the plan's first stride gives, Q learnt by
    # IQL with `stp train-value RUN_DIR --kind action` first.
    ranking: Literal["critic", "state-value", "action-value"] = "critic"
    noise_seed: int = 0  # sampling-noise seed of environment 0 (environment j: noise_seed + j)
    # torch.compile the shortcut model (same plans within float rounding): faster per
    # call after a one-time compile of seconds to a minute; eager where compiling fails.
    compile: bool = False

    def __post_init__(self) -> None:
        _require(
            self.sampling_steps is None or 1 <= self.sampling_steps <= MAX_SAMPLING_STEPS,
            f"--sampling-steps in [1, {MAX_SAMPLING_STEPS}]",
        )
        _require(self.candidates is None or self.candidates >= 1, "--candidates >= 1")
        _require(0.0 <= self.warm_start_t < 1.0, "--warm-start-t in [0, 1)")
        _require(0.0 <= self.feasibility_weight < math.inf, "--feasibility-weight finite, >= 0")
        _require(0.0 < self.noise_scale < math.inf, "--noise-scale finite, > 0")
        _require(self.top_actions is None or self.top_actions >= 1, "--top-actions >= 1")
        _require(0 <= self.noise_seed < 2**32, "--noise-seed in [0, 2^32)")

    @property
    def value_kind(self) -> ValueKind | None:
        """The value `stp train-value` trains for this ranking (None: the critic ranks)."""
        if self.ranking == "state-value":
            return "state"
        return "action" if self.ranking == "action-value" else None

    def resolve(self, task: TaskSpec) -> PlannerConfig:
        """K, C, the warm-start shift, Psi's rule and the top actions filled from `task` where
        not given: the one place they are defaulted."""
        return dataclasses.replace(
            self,
            sampling_steps=self.sampling_steps or task.sampling_steps,
            candidates=self.candidates or task.candidates,
            warm_start_shift=(
                task.warm_start_shift if self.warm_start_shift is None else self.warm_start_shift
            ),
            feasibility_mode=self.feasibility_mode or task.feasibility_mode,
            top_actions=self.top_actions or task.top_actions,
        )

    def from_episode(self, first: int) -> PlannerConfig:
        """The config of a planner whose environment 0 runs episode `first` of a rollout:
        episode i's sampling noise is seeded noise_seed + i, whatever the batching."""
        return dataclasses.replace(self, noise_seed=self.noise_seed + first)

    def label(self) -> str:
        """A file-name-safe name of resolved settings, e.g. K3-C30-warm-fea5."""
        label = f"K{self.sampling_steps}-C{self.candidates}-"
        label += "warm" if self.warm_start else "nowarm"
        if self.warm_start and self.warm_start_t != 0.3:
            label += f"{self.warm_start_t:g}"
        if self.warm_start and self.warm_start_shift:
            label += "-shift"
        if self.noise_scale != 1.0:
            label += f"-scale{self.noise_scale:g}"
        if self.top_actions not in (None, 1):
            label += f"-top{self.top_actions}"
        if self.ranking == "state-value":
            label += "-sv"
        elif self.ranking == "action-value":
            label += "-qv"
        if self.noise_seed:
            label += f"-noise{self.noise_seed}"
        if not self.feasibility:
            return label + "-nofea"
        mode = "" if self.feasibility_mode == "any" else self.feasibility_mode
        return label + f"-fea{self.feasibility_weight:g}{mode}"


def _require(ok: bool, what: str) -> None:
    if not ok:
        raise ValueError(f"invalid option: need {what}")
