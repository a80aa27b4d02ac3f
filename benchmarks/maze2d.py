"""Maze2D and AntMaze over training seeds: STP's defaults and its ablations.

For every task x training seed, STP is trained once with the task's defaults (cached under
--root as `<task>-seed<S>`; `--arrivals` also trains the earlier pipeline, the controller's
arrival-to-arrival episodes and sparse critic target, as `<task>-arrivals-seed<S>`), then
each planner variant is evaluated on episode seeds --episode-seed .. + episodes - 1
(cached in the run's eval/ folder). A variant's score is the mean over training seeds
of each seed's mean episode score, +- the standard error over seeds, for the D4RL plain
sum ("d4rl") and, for Maze2D, the after-first-arrival score ("sticky", see
stp/evaluation/scores.py; AntMaze episodes end on arrival, so its one protocol is
D4RL's). Records are merged into benchmarks/results/<domain>.json (maze2d.json,
antmaze.json), one per (task, variant, protocol, episode seeds), replacing older ones.

    python benchmarks/maze2d.py --tasks maze2d-medium --seeds 0 1 2 --episodes 50 \\
        --variants stp stp-no-warm-start stp-no-psi stp-k1-no-warm-start
    python benchmarks/maze2d.py --tasks antmaze-medium-play --seeds 0 1 2 \\
        --variants stp stp-no-warm-start
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
from _common import OUT, table

from stp.data.sources import generate_if_missing
from stp.evaluation.evaluate import evaluate_run
from stp.evaluation.scores import standard_error
from stp.planning.planner import PlannerConfig
from stp.tasks import get_task
from stp.training.checkpoint import load_checkpoint
from stp.training.config import DataConfig, TrainConfig, resolve_config
from stp.training.run_dir import RunPaths, resumes
from stp.training.trainer import train

RESULTS = Path(__file__).parent / "results"


def results_path(task: str) -> Path:
    return RESULTS / f"{get_task(task).domain}.json"


# Planner variants by record name; "arrivals" variants use the earlier pipeline's run.
VARIANTS: dict[str, PlannerConfig] = {
    "stp": PlannerConfig(),
    "stp-no-warm-start": PlannerConfig(warm_start=False),
    "stp-no-psi": PlannerConfig(feasibility=False),
    "stp-psi-count": PlannerConfig(feasibility_mode="count"),
    "stp-k1": PlannerConfig(sampling_steps=1),
    "stp-k2": PlannerConfig(sampling_steps=2),
    "stp-k1-no-warm-start": PlannerConfig(sampling_steps=1, warm_start=False),
    "stp-k2-no-warm-start": PlannerConfig(sampling_steps=2, warm_start=False),
    "stp-arrivals": PlannerConfig(),
}


def trained_run(task: str, seed: int, steps: int | None, root: Path, arrivals: bool) -> Path:
    """Train (or resume, or reuse) one run; returns its directory."""
    name = f"{task}-arrivals-seed{seed}" if arrivals else f"{task}-seed{seed}"
    config = resolve_config(
        TrainConfig(
            task=task,
            steps=steps,
            seed=seed,
            run_dir=root / name,
            data=DataConfig(maze_paths="arrivals" if arrivals else "goal"),
        )
    )
    resume = resumes(config)
    if resume and load_checkpoint(RunPaths(root / name).last)["meta"]["step"] >= config.steps:
        return root / name  # finished: no lock taken, so evaluations can run side by side
    generate_if_missing(get_task(task), progress=False)
    train(config, resume=resume)
    return root / name


def evaluated(run_dir: Path, planner: PlannerConfig, episodes: int, seed: int) -> dict:
    """The run's evaluation JSON for these settings, computed only if not there yet."""
    config = json.loads((run_dir / "config.json").read_text())
    planner = planner.resolve(get_task(config["task"]))
    cached = run_dir / "eval" / f"{planner.label()}-n{episodes}-seed{seed}.json"
    if not cached.exists():
        evaluate_run(run_dir, planner, episodes=episodes, seed=seed, progress=False)
    return json.loads(cached.read_text())


def over_seeds(values: list[float]) -> tuple[float, float | None]:
    mean = float(np.mean(values))
    return mean, standard_error(np.asarray(values)) if len(values) > 1 else None


def records(task: str, variant: str, results: list[dict], args: argparse.Namespace) -> list[dict]:
    """One record per protocol from the per-seed evaluation JSONs."""
    out = []
    for protocol, key in (("d4rl", "score_mean"), ("sticky", "sticky_score_mean")):
        if any(r.get(key) is None for r in results):
            continue  # no sticky protocol outside Maze2D
        per_seed = [r[key] for r in results]
        mean, se = over_seeds(per_seed)
        out.append(
            {
                "task": task,
                "variant": variant,
                "protocol": protocol,
                "score_mean": round(mean, 2),
                "score_se": None if se is None else round(se, 2),
                "seeds": len(results),
                "episodes": results[0]["episodes"],
                "episode_seeds": f"{args.episode_seed}..{args.episode_seed + args.episodes - 1}",
                "per_seed": [round(v, 2) for v in per_seed],
                "success_rate": round(float(np.mean([r["success_rate"] for r in results])), 3),
                "train_steps": results[0]["train_step"],
                "preset": "cpu",
                "date": time.strftime("%Y-%m-%d", time.gmtime()),
            }
        )
    return out


def merge(new: list[dict], path: Path) -> None:
    """Replace the records of the same (task, variant, protocol, episode seeds) in `path`."""
    old = json.loads(path.read_text()) if path.exists() else []
    key = ("task", "variant", "protocol", "episode_seeds")
    fresh = {tuple(r[k] for k in key) for r in new}
    kept = [r for r in old if tuple(r.get(k) for k in key) not in fresh]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(kept + new, indent=2) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--tasks", nargs="+", default=["maze2d-umaze", "maze2d-medium"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--variants", nargs="+", default=["stp"], choices=sorted(VARIANTS))
    parser.add_argument("--steps", type=int, default=None, help="training steps (task default)")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument(
        "--episode-seed", type=int, default=0, help="first episode seed (tune on 1000+)"
    )
    parser.add_argument("--root", type=Path, default=None, help="default: runs/<domain>")
    parser.add_argument("--no-save", action="store_true", help="print only (for tuning)")
    args = parser.parse_args()
    rows: list[dict] = []
    for task in args.tasks:
        for variant in args.variants:
            arrivals = variant == "stp-arrivals"
            results = []
            root = args.root or Path("runs") / get_task(task).domain
            for seed in args.seeds:
                run_dir = trained_run(task, seed, args.steps, root, arrivals)
                planner = dataclasses.replace(VARIANTS[variant])
                results.append(evaluated(run_dir, planner, args.episodes, args.episode_seed))
            new = records(task, variant, results, args)
            rows += new
            if not args.no_save:
                merge(new, results_path(task))
            for r in new:
                print(
                    f"{task} {variant} {r['protocol']}: {r['score_mean']} ± {r['score_se']} "
                    f"({r['per_seed']})",
                    flush=True,
                )
    shown = [{k: r[k] for k in ("task", "variant", "protocol", "score_mean", "score_se",
              "seeds", "episodes", "success_rate")} for r in rows]  # fmt: skip
    print(table(shown))
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{get_task(args.tasks[0]).domain}.md").write_text(table(shown) + "\n")


if __name__ == "__main__":
    main()
