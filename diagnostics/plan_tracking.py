"""Does the agent get where its plans say, and do its plans keep their intent? The planner
in closed loop.

Plays `--episodes` episodes (reset seeds `--seed` on) with the run's planner, as `stp
evaluate` does, and measures over the state's leading positions (x, y in the mazes, the
robot's 9 joint positions in the Kitchen):
- `reach_error`: how far the state M steps later ends from the selected plan's first
  subgoal s_{k+M}, the target h was given;
- `executed_move`: how far the state moves in those M steps;
- `plan_drift`: how far the plan selected M steps later has moved the plan's later
  subgoals (token j + 1 of the first against token j of the second, averaged over j):
  a plan that the next plan carries on scores 0.

Beside `diagnostics/inverse_dynamics.py`, whose Kitchen report gives the same two
distances for h following the data's own subgoals, this says whether the planned
subgoals are ones h can reach and whether the planner sticks to them.

    python diagnostics/plan_tracking.py runs/kitchen/kitchen-partial-seed0 --episodes 3
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import stp
from stp.envs.kitchen import FRANKA_ROBOT_POSITIONS


def tracking(states: np.ndarray, plans: np.ndarray, stride: int) -> dict[str, list[float]]:
    """Per decision: states (T + 1, P) seen, plans (T, H, P) selected, positions only."""
    last = len(plans) - stride
    return {
        "reach_error": [
            float(np.linalg.norm(states[t + stride] - plans[t, 1])) for t in range(last)
        ],
        "executed_move": [
            float(np.linalg.norm(states[t + stride] - states[t])) for t in range(last)
        ],
        "plan_drift": [
            float(np.linalg.norm(plans[t + stride, 1:-1] - plans[t, 2:], axis=-1).mean())
            for t in range(last)
        ],
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1000, help="first reset seed")
    parser.add_argument("--episode-length", type=int, default=None, help="default: the task's")
    parser.add_argument("--candidates", type=int, default=None, help="C (default: the task's)")
    parser.add_argument("--no-warm-start", action="store_true")
    parser.add_argument("--warm-start-t", type=float, default=0.3)
    args = parser.parse_args()

    policy = stp.load_policy(
        args.run_dir,
        candidates=args.candidates,
        warm_start=not args.no_warm_start,
        warm_start_t=args.warm_start_t,
    )
    run = policy.run
    task, stride = run.task, run.stride
    dims = FRANKA_ROBOT_POSITIONS.stop if task.domain == "kitchen" else 2
    env = task.make_env()
    measured: dict[str, list[float]] = {"reach_error": [], "executed_move": [], "plan_drift": []}
    scores = []
    for episode in range(args.episodes):
        observation, _ = env.reset(seed=args.seed + episode)
        policy.reset()
        states, plans, episode_return = [observation[:dims]], [], 0.0
        for _ in range(args.episode_length or task.episode_length):
            action = policy.act(observation)
            plan = policy.last_plan
            assert plan is not None  # set by act()
            plans.append(plan[:, :dims])
            observation, reward, terminated, truncated, _ = env.step(action)
            states.append(observation[:dims])
            episode_return += float(reward)
            if terminated or truncated:
                break
        for key, values in tracking(np.array(states), np.array(plans), stride).items():
            measured[key] += values
        scores.append(task.normalize_score(episode_return))
    env.close()
    print(json.dumps({"run": str(args.run_dir), "step": run.step, "position_dims": dims,
                      "stride": stride, "episodes": args.episodes, "scores": scores,
                      **{key: float(np.mean(v)) for key, v in measured.items()}},
                     indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
