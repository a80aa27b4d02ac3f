"""Headline scores over training seeds: STP (the task's defaults) against d3rlpy's baselines.

For every task and training seed: STP is trained with the task's settings and scored
with its default planner; with --baselines, BC, IQL and TD3+BC are trained by d3rlpy on
the same file with the same seed and rolled out by the same loop. A method's score is the mean
over seeds of each seed's mean normalised episode score, +- the standard error over
seeds (n/a for one seed). The data are the generated seed-0 files for every training
seed, as D4RL gives one file per task. Runs are kept under --root and reused.

    python benchmarks/scores.py --tasks hopper-medium hopper-medium-replay --seeds 0 1 2
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from _common import OUT, over_seeds, save, table
from _d3rlpy import ALGOS, evaluate_baseline
from _stp_runs import evaluated, trained

from stp.planning.config import PlannerConfig


def mean_and_error(per_seed: list[float]) -> str:
    """Mean +- standard error over seeds of the per-seed mean scores."""
    mean, se = over_seeds(per_seed)
    return f"{mean:.1f} ± n/a" if se is None else f"{mean:.1f} ± {se:.1f}"


def row(task: str, method: str, per_seed: list[float], train_seconds: list[float]) -> dict:
    return {
        "task": task,
        "method": method,
        "seeds": len(per_seed),
        "score": mean_and_error(per_seed),
        "per_seed": ", ".join(f"{s:.1f}" for s in per_seed),
        "train_minutes": float(np.mean(train_seconds)) / 60,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--tasks", nargs="+", required=True)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument(
        "--steps", type=int, default=None, help="STP training steps (default: the task's)"
    )
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per seed")
    parser.add_argument("--baselines", action="store_true", help="add d3rlpy BC, IQL and TD3+BC")
    parser.add_argument("--baseline-steps", type=int, default=20_000)
    parser.add_argument(
        "--baseline-seeds",
        nargs="+",
        type=int,
        default=None,
        help="training seeds of the baselines (default: --seeds); they cost more than STP here",
    )
    parser.add_argument("--root", type=Path, default=Path("runs/bench"))
    parser.add_argument("--name", default="scores", help="output file name under out/")
    args = parser.parse_args()
    rows = []
    for task in args.tasks:
        scores, seconds = [], []
        for seed in args.seeds:
            # Seed 0 is the STP run of benchmarks/variants.py, so the two scripts share it.
            name = "stp" if seed == 0 else f"stp-seed{seed}"
            run_dir, spent = trained(task, name, 1.0, args.steps, args.root, seed)
            scores.append(evaluated(run_dir, PlannerConfig(), args.episodes)["score_mean"])
            seconds.append(spent)
        rows.append(row(task, "STP", scores, seconds))
        print(rows[-1], flush=True)
        if not args.baselines:
            continue
        for algo in ALGOS:
            results = [
                evaluate_baseline(task, algo, args.baseline_steps, seed, args.episodes, args.root)
                for seed in args.baseline_seeds or args.seeds
            ]
            rows.append(
                row(
                    task,
                    f"d3rlpy {algo.upper()} ({args.baseline_steps} steps)",
                    [r.summary.score_mean for r in results],
                    [r.train_seconds for r in results],
                )
            )
            print(rows[-1], flush=True)
    markdown = table(rows)
    print(markdown)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{args.name}.md").write_text(markdown + "\n")
    print(f"saved {save(args.name, rows, seeds=args.seeds, episodes=args.episodes)}")


if __name__ == "__main__":
    main()
