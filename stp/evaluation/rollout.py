"""Episodes of the planner in many environments at once (one planner call per step)."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from stp.planning.planner import PlannerConfig, PlanStep, STPPlanner
from stp.tasks import TaskSpec
from stp.training.run_dir import TrainedRun


@dataclass
class RolloutResult:
    returns: np.ndarray  # (episodes,) plain sum of rewards
    successes: np.ndarray  # (episodes,) bool: any reward earned
    paths: np.ndarray  # (episodes, T + 1, obs_dim) visited states
    recorded: dict[int, PlanStep] = field(default_factory=dict)  # step -> plans of that step
    plan_seconds: float = 0.0  # wall time spent in the planner
    plan_calls: int = 0  # planner calls (one per environment step per batch)


def rollout(
    run: TrainedRun,
    planner_config: PlannerConfig,
    episodes: int,
    seed: int = 0,
    parallel: int = 50,
    record_steps: tuple[int, ...] = (),
    progress: bool = True,
) -> RolloutResult:
    """Run `episodes` episodes, `parallel` at a time; episode i is reset with seed + i."""
    task: TaskSpec = run.task
    returns = np.zeros(episodes)
    successes = np.zeros(episodes, dtype=bool)
    paths: list[np.ndarray] = []
    recorded: dict[int, PlanStep] = {}
    plan_seconds, plan_calls = 0.0, 0
    batches = range(0, episodes, parallel)
    bar = tqdm(
        total=episodes * task.episode_length,
        desc=f"evaluate {task.name}",
        disable=not progress,
        unit="step",
    )
    for first in batches:
        ids = list(range(first, min(first + parallel, episodes)))
        envs = [task.make_env() for _ in ids]
        planner = STPPlanner(
            run,
            dataclasses.replace(planner_config, noise_seed=planner_config.noise_seed + first),
            envs[0].action_space.low,
            envs[0].action_space.high,
        )
        obs = np.stack([env.reset(seed=seed + i)[0] for env, i in zip(envs, ids, strict=True)])
        path = [obs]
        for step in range(task.episode_length):
            tick = time.perf_counter()
            plan = planner.act(obs)
            plan_seconds += time.perf_counter() - tick
            plan_calls += 1
            if first == 0 and step in record_steps:
                recorded[step] = plan
            next_obs = []
            for j, env in enumerate(envs):
                o, reward, terminated, _, _ = env.step(plan.actions[j])
                returns[ids[j]] += reward
                successes[ids[j]] |= reward > 0
                next_obs.append(o)
                # Every env has the same time limit; a terminated one (e.g. a fallen
                # hopper) stops collecting reward but keeps stepping harmlessly.
                if terminated:
                    envs[j] = _Finished(o, env)
            obs = np.stack(next_obs)
            path.append(obs)
            bar.update(len(ids))
        for env in envs:
            env.close()
        paths.append(np.stack(path, axis=1))
    bar.close()
    return RolloutResult(
        returns, successes, np.concatenate(paths), recorded, plan_seconds, plan_calls
    )


class _Finished:
    """Stands in for an environment whose episode terminated: frozen, no more reward."""

    def __init__(self, last_obs: np.ndarray, env):
        self.last_obs, self.env = last_obs, env

    def step(self, action):
        return self.last_obs, 0.0, True, False, {}

    def close(self) -> None:
        self.env.close()
