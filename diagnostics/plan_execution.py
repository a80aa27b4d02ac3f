"""Is an AntMaze run held back by its plans or by its inverse dynamics? Swap the executor.

Runs D4RL's evaluation with the run's planner (its defaults: K, C, warm start, wall
penalty) and executes the selected plan in one of two ways:
- `inverse-dynamics`: the run's a = h(s_k, s_{k+M}), what `stp evaluate` does;
- `behaviour`: the SAC ant that collected the data (`stp data generate` saved it),
  commanded towards the x, y of the selected plan's token `--token` (25 steps ahead for
  token 1). It walks where it is sent (`benchmarks/ant_policy.py`: 50-80% success on
  BFS waypoints), so its success says how good the plans are as waypoints.

The behaviour ant is not part of the method (an offline agent has no such controller);
it only separates the two failure causes. Use episode seeds other than the reported
ones (the default 1000 on) for such choices.

    python diagnostics/plan_execution.py runs/antmaze/antmaze-medium-play-seed0 \
        --executor behaviour --episodes 20
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

from stp.data.generate.ant_policy import ant_policy_path, load_ant_policy
from stp.data.generate.antmaze import actions_towards
from stp.data.paths import resolve_data_dir
from stp.envs.rollout import BatchedPolicy, rollout
from stp.planning.config import PlannerConfig
from stp.planning.planner import PlanStep, STPPlanner
from stp.runs.run_dir import load_run

if TYPE_CHECKING:
    from stable_baselines3 import SAC


class BehaviourExecutor:
    """The planner's choice, executed by the behaviour ant walking towards one token."""

    def __init__(self, planner: STPPlanner, ant: SAC, token: int):
        self.planner, self.ant, self.token = planner, ant, token

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> PlanStep:
        step = self.planner.act(observations, rows)
        plans, chosen = step.candidates, step.best
        targets = plans[np.arange(len(observations)), chosen, self.token, :2]
        actions = actions_towards(self.ant, observations, targets)
        return dataclasses.replace(step, actions=actions)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("run_dir", type=Path)
    parser.add_argument(
        "--executor", choices=["inverse-dynamics", "behaviour"], default="behaviour"
    )
    parser.add_argument(
        "--token", type=int, default=1, help="plan token the behaviour ant walks to"
    )
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1000, help="episode i is reset with seed + i")
    parser.add_argument("--ant-seed", type=int, default=0, help="the behaviour ant's training seed")
    parser.add_argument(
        "--episode-length", type=int, default=None, help="steps per episode (default: the task's)"
    )
    args = parser.parse_args()

    run = load_run(args.run_dir)
    if run.task.domain != "antmaze":
        raise SystemExit(
            f"{run.task.name}: the behaviour executor is the AntMaze ant; give an AntMaze run"
        )
    if not 1 <= args.token < run.horizon:
        raise SystemExit(f"--token must be in [1, {run.horizon - 1}], got {args.token}")
    config = PlannerConfig().resolve(run.task)
    ant = None
    if args.executor == "behaviour":
        ant = load_ant_policy(ant_policy_path(args.ant_seed, resolve_data_dir(None)))

    def make_policy(first: int, action_space: gym.spaces.Box) -> BatchedPolicy:
        planner = STPPlanner(run, config.from_episode(first), action_space.low, action_space.high)
        return planner if ant is None else BehaviourExecutor(planner, ant, args.token)

    began = time.perf_counter()
    result = rollout(
        run.task.make_env,
        args.episode_length or run.task.episode_length,
        make_policy,
        args.episodes,
        args.seed,
        parallel=args.episodes,
        progress=False,
    )
    print(
        json.dumps(
            {
                "run": str(args.run_dir),
                "train_step": run.step,
                "executor": args.executor,
                "token": args.token if ant is not None else None,
                "episodes": args.episodes,
                "seed": args.seed,
                "success_rate": float(result.successes.mean()),
                "seconds": round(time.perf_counter() - began),
            }
        )
    )


if __name__ == "__main__":
    main()
