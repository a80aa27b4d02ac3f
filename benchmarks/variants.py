"""STP against its ablations, a many-step flow-matching planner and d3rlpy, on one task.

Trains two runs on the same generated data with the same seed, network and steps:
STP (lambda_SC = 1) and the same network trained by flow matching only (lambda_SC = 0).
Then evaluates, under the same protocol and episode seeds: STP with K = 1, 2, 3; STP
without warm start; STP without the feasibility penalty (mazes only); flow matching with
K = 1, 3 and 20 (the many-step, Diffuser-style baseline); with --baselines d3rlpy's BC,
IQL and TD3+BC trained on the same file (in .venv-d3rlpy, see setup_d3rlpy.sh) and rolled out by the
same loop. Runs are kept under runs/bench/ and are resumed, not retrained, when the
script is run again.

Speed: each planner row reports its per-action latency during the evaluation and the
FLOP/s it achieved there (matmul-like FLOPs of one planner call, counted by torch's
FlopCounterMode on the same run and batch, divided by the measured seconds per call),
as a share of this machine's fp32 matmul FLOP/s measured at the start of the same run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from _common import OUT, matmul_flops, save, table
from _d3rlpy import ALGOS, evaluate_baseline
from _stp_runs import evaluated, trained
from torch.utils.flop_counter import FlopCounterMode

from stp.envs.rollout import action_bounds
from stp.planning.config import PlannerConfig
from stp.planning.planner import STPPlanner
from stp.runs.run_dir import load_run
from stp.tasks import get_task


def d3rlpy_rows(task: str, steps: int, episodes: int, root: Path) -> list[dict]:
    rows = []
    for algo in ALGOS:
        result = evaluate_baseline(task, algo, steps, 0, episodes, root)
        summary = result.summary
        rows.append(
            {
                "variant": f"d3rlpy {algo.upper()} ({steps} steps)",
                "task": task,
                "episodes": summary.episodes,
                "score": f"{summary.score_mean:.1f} ± {summary.score_sem:.1f}",
                "success": summary.success_rate,
                "ms_per_action": 1000 * result.seconds_per_action,
                "train_minutes": result.train_seconds / 60,
                "GFLOP_per_s": None,
                "share_of_matmul_peak": None,
            }
        )
        print(rows[-1], flush=True)
    return rows


def planner_call_flops(run_dir: Path, planner: PlannerConfig, n_env: int) -> int:
    """Matmul-like FLOPs of one planner call over `n_env` environments (weights and
    observations do not change the count, so random observations stand in)."""
    run = load_run(run_dir)
    env = run.task.make_env()
    policy = STPPlanner(run, planner, *action_bounds(env))
    env.close()
    obs = np.random.default_rng(0).normal(size=(n_env, len(run.normalizer.mean)))
    with FlopCounterMode(display=False) as counter:
        policy.act(obs)
    return counter.get_total_flops()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--tasks",
        "--task",
        nargs="+",
        default=["maze2d-umaze", "maze2d-medium", "maze2d-large"],
        help="tasks to run one after another (default: the three mazes)",
    )
    parser.add_argument(
        "--steps", type=int, default=None, help="training steps per run (default: the task's)"
    )
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--root", type=Path, default=Path("runs/bench"))
    parser.add_argument(
        "--many-step-episodes",
        type=int,
        default=None,
        help="episodes for the K=20 row (default: --episodes); it is slow",
    )
    parser.add_argument("--baselines", action="store_true", help="add d3rlpy BC, IQL and TD3+BC")
    parser.add_argument("--baseline-steps", type=int, default=20_000)
    parser.add_argument("--only-baselines", action="store_true")
    args = parser.parse_args()
    for task in args.tasks:
        # The yardstick is measured again per task: this machine's speed drifts.
        peak = matmul_flops()
        print(f"fp32 matmul (1024^3, {torch.get_num_threads()} threads): {peak / 1e9:.1f} GFLOP/s")
        if args.only_baselines:
            rows = d3rlpy_rows(task, args.baseline_steps, args.episodes, args.root)
            print(table(rows))
            print(f"saved {save(f'd3rlpy_{task}', rows)}")
        else:
            rows = planner_rows(task, args, peak)
            if args.baselines:
                rows += d3rlpy_rows(task, args.baseline_steps, args.episodes, args.root)
            markdown = table(rows) + f"\n\nfp32 matmul (1024^3): {peak / 1e9:.1f} GFLOP/s"
            print(markdown)
            (OUT / f"variants_{task}.md").write_text(markdown + "\n")
            print(f"saved {save(f'variants_{task}', rows, matmul_flops_per_s=peak)}")


def planner_rows(task: str, args: argparse.Namespace, peak: float) -> list[dict]:
    """Train STP and flow matching on `task`, then evaluate every planner variant."""
    stp_run, stp_seconds = trained(task, "stp", 1.0, args.steps, args.root)
    fm_run, fm_seconds = trained(task, "flow-matching", 0.0, args.steps, args.root)
    variants = [
        ("STP K=1", stp_run, stp_seconds, PlannerConfig(sampling_steps=1)),
        ("STP K=2", stp_run, stp_seconds, PlannerConfig(sampling_steps=2)),
        ("STP K=3", stp_run, stp_seconds, PlannerConfig(sampling_steps=3)),
        (
            "STP K=3, no warm start",
            stp_run,
            stp_seconds,
            PlannerConfig(sampling_steps=3, warm_start=False),
        ),
    ]
    if get_task(task).domain == "maze2d":
        variants.append(
            (
                "STP K=3, no feasibility penalty",
                stp_run,
                stp_seconds,
                PlannerConfig(sampling_steps=3, feasibility=False),
            )
        )
    variants += [
        ("flow matching K=1", fm_run, fm_seconds, PlannerConfig(sampling_steps=1)),
        ("flow matching K=3", fm_run, fm_seconds, PlannerConfig(sampling_steps=3)),
        ("flow matching K=20", fm_run, fm_seconds, PlannerConfig(sampling_steps=20)),
    ]
    many_step = args.many_step_episodes or args.episodes
    rows = []
    for label, run_dir, seconds, planner in variants:
        episodes = many_step if planner.sampling_steps == 20 else args.episodes
        result = evaluated(run_dir, planner, episodes)
        per_call = result["seconds_per_planner_call"]
        per_action = per_call / result["environments_per_call"]
        flops = planner_call_flops(run_dir, planner, result["environments_per_call"])
        rows.append(
            {
                "variant": label,
                "task": task,
                "episodes": result["episodes"],
                "score": f"{result['score_mean']:.1f} ± {result['score_sem']:.1f}",
                "success": result["success_rate"],
                "ms_per_action": 1000 * per_action,
                "train_minutes": seconds / 60,
                "GFLOP_per_s": flops / per_call / 1e9,
                "share_of_matmul_peak": flops / per_call / peak,
            }
        )
        print(rows[-1], flush=True)
    return rows


if __name__ == "__main__":
    main()
