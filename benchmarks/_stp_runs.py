"""STP runs for the benchmark scripts: trained once under runs/bench/, evaluated once.

Both are cached on disk, so a benchmark killed half way is rerun by the same command.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from stp.evaluation.evaluate import evaluate_run, variant_label
from stp.objectives.shortcut import ShortcutObjectiveConfig
from stp.planning.planner import PlannerConfig
from stp.tasks import get_task
from stp.training.config import TrainConfig
from stp.training.run_dir import RunPaths, read_config
from stp.training.trainer import train


def trained(
    task: str, name: str, lambda_sc: float, steps: int | None, root: Path, seed: int = 0
) -> tuple[Path, float]:
    """Train (or resume) run `<root>/<task>-<name>`; returns it and its training seconds.

    `steps` None means the task's default length (`TaskSpec.train_steps`).
    """
    steps = get_task(task).train_steps if steps is None else steps
    run_dir = root / f"{task}-{name}"
    timing = run_dir / "train_seconds.json"
    spent = json.loads(timing.read_text())["seconds"] if timing.exists() else 0.0
    exists = RunPaths(run_dir).last.exists()
    trained_steps = read_config(run_dir).steps if exists else steps
    if trained_steps != steps:
        # Its cached evaluations belong to the old length, so it is not trained further.
        raise SystemExit(
            f"{run_dir} was trained for {trained_steps} steps, not {steps}; "
            "pass another --root for this training length"
        )
    tick = time.perf_counter()
    if exists:
        train(resume=run_dir)
    else:
        config = TrainConfig(
            task=task,
            steps=steps,
            run_dir=run_dir,
            seed=seed,
            objective=ShortcutObjectiveConfig(lambda_sc=lambda_sc),
        )
        train(config)
    if not exists or not timing.exists():
        spent += time.perf_counter() - tick
        timing.write_text(json.dumps({"seconds": spent}) + "\n")
    return run_dir, spent


def evaluated(run_dir: Path, planner: PlannerConfig, episodes: int) -> dict:
    """The run's evaluation JSON for these settings, computed only if not there yet."""
    run = read_config(run_dir)
    task = get_task(run.task)
    steps = planner.sampling_steps or task.sampling_steps
    label = variant_label(planner, steps, planner.candidates or task.candidates)
    cached = run_dir / "eval" / f"{label}-n{episodes}-seed0.json"
    if cached.exists():
        return json.loads(cached.read_text())
    _, out = evaluate_run(run_dir, planner, episodes=episodes)
    return json.loads(out.read_text())
