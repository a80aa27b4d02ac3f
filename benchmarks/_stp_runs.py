"""STP runs for the benchmark scripts: trained once under runs/bench/, evaluated once.

Both are cached on disk, so a benchmark killed half way is rerun by the same command.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

from _data_stamp import StaleDataError, check_data_file, stamp_data_file, stamped_fingerprint
from filelock import FileLock

from stp.data.generation import generate_if_missing
from stp.envs.maze import MAZE2D_STARTS
from stp.evaluation.evaluate import evaluate_run
from stp.objectives.config import ShortcutObjectiveConfig
from stp.planning.config import PlannerConfig
from stp.runs.checkpoint import load_checkpoint
from stp.runs.config import RunConfig, TrainConfig, resolve_config
from stp.runs.run_dir import RunPaths, read_config, trained_step
from stp.runs.value_file import read_value, value_settings
from stp.tasks import get_task
from stp.training.resuming import resumes
from stp.training.trainer import train, training_episodes
from stp.training.value import train_value
from stp.training.value_config import ValueConfig


def train_or_reuse(
    config: RunConfig, progress: bool = True, device: str = "cpu", data_file: Path | None = None
) -> Path:
    """Train `config`'s run, resume it, or reuse it when finished; returns its directory.

    A finished run is returned without taking its lock, so evaluations run side by side;
    one with other settings in the same directory is refused (`resumes`). `data_file`, the
    generated file the run learns from, is stamped into a run trained here (the trainer
    refuses to resume a run on other data) and checked against a finished run's stamp; a
    finished run without one is stamped once its checkpoint shows it trained on this file.
    """
    resume = resumes(config)
    if resume and trained_step(config.run_dir) >= config.steps:
        if data_file is not None and stamped_fingerprint(config.run_dir) is None:
            stamp_if_trained_on(config, data_file)
        elif data_file is not None:
            check_data_file(config.run_dir, data_file)
        return config.run_dir
    train(config, resume=resume, progress=progress, device=device)
    if data_file is not None:
        stamp_data_file(config.run_dir, data_file)
    return config.run_dir


def stamp_if_trained_on(config: RunConfig, data_file: Path) -> None:
    """Stamp a finished run that carries no stamp with `data_file`, once its checkpoint's
    fingerprint of the episodes it trained on is that of the episodes the file gives now;
    refuse the run otherwise."""
    trained_on = load_checkpoint(RunPaths(config.run_dir).last)["meta"]["data_fingerprint"]
    episodes, _ = training_episodes(get_task(config.task), config.data)
    if episodes.fingerprint() != trained_on:
        raise StaleDataError(
            f"{config.run_dir} was trained on other data than {data_file} holds now; delete "
            "the folder to retrain it on this file, or pass another --root"
        )
    stamp_data_file(config.run_dir, data_file)


def trained(
    task: str,
    name: str,
    lambda_sc: float,
    steps: int | None,
    root: Path,
    seed: int = 0,
    device: str = "cpu",
) -> tuple[Path, float]:
    """Train (or resume) run `<root>/<task>-<name>`; returns it and its training seconds.

    `steps` None means the task's default length (`TaskSpec.train_steps`); a cached run
    trained for another length is refused by `resumes` (pass another --root). `device`
    is where it trains (not part of the run: a cached run is reused on any device).
    """
    run_dir = root / f"{task}-{name}"
    config = resolve_config(
        TrainConfig(
            task=task,
            steps=steps,
            run_dir=run_dir,
            seed=seed,
            objective=ShortcutObjectiveConfig(lambda_sc=lambda_sc),
        )
    )
    timing = run_dir / "train_seconds.json"
    spent = json.loads(timing.read_text())["seconds"] if timing.exists() else 0.0
    data_file = generate_if_missing(get_task(task), progress=False)
    tick = time.perf_counter()
    train_or_reuse(config, device=device, data_file=data_file)
    spent += time.perf_counter() - tick  # a reused run adds about nothing
    timing.write_text(json.dumps({"seconds": spent}) + "\n")
    return run_dir, spent


def evaluated(
    run_dir: Path, planner: PlannerConfig, episodes: int, seed: int = 0, device: str = "cpu"
) -> dict:
    """The run's evaluation JSON for these settings, computed only if not there yet (or,
    on Maze2D, if it was made under PointMaze's start rule rather than D4RL's, or, ranked
    by a trained value, if another value ranked it), with the run's training time and DiT
    sizes (plus the value's training time) and the fingerprint of the file it was trained
    on (None for a run the sweep did not stamp)."""
    config = read_config(run_dir)
    task = get_task(config.task)
    planner = planner.resolve(task)
    cached = RunPaths(run_dir).evaluation(planner.label(), trained_step(run_dir), episodes, seed)
    cached.parent.mkdir(parents=True, exist_ok=True)
    extra_seconds, ranked_by = 0.0, None
    if planner.value_kind is not None:  # its value first, with stp train-value's defaults
        value_config = ValueConfig(kind=planner.value_kind)
        value = read_value(train_value(run_dir, value_config, progress=False))
        extra_seconds, ranked_by = value["seconds"], value_settings(value)
    # Two sweeps wanting the same evaluation: the second waits and reads the first's.
    with FileLock(str(cached.with_suffix(".lock"))):
        result = json.loads(cached.read_text()) if cached.exists() else None
        if (
            result is None
            or (task.domain == "maze2d" and result.get("starts") != MAZE2D_STARTS)
            or result.get(f"{planner.value_kind}_value") != ranked_by  # by another value
        ):
            evaluate_run(
                run_dir, planner, episodes=episodes, seed=seed, progress=False, device=device
            )
            result = json.loads(cached.read_text())
    sizes = {"width": config.model.hidden, "depth": config.model.depth}
    seconds = logged_train_seconds(run_dir)
    seconds = None if seconds is None else seconds + extra_seconds
    fingerprint = stamped_fingerprint(run_dir)
    return {**result, "train_seconds": seconds, **sizes, "data_fingerprint": fingerprint}


def logged_train_seconds(run_dir: Path) -> float | None:
    """The run's training time from its log.csv (each row's steps over its steps/s, so a
    resumed run counts every stretch it trained); None without a log."""
    log = RunPaths(run_dir).log_csv
    if not log.is_file():
        return None
    seconds, previous = 0.0, 0
    with open(log, newline="") as f:
        for row in csv.DictReader(f):
            step, rate = int(row["step"]), float(row["steps_per_s"])
            seconds += (step - previous) / rate if rate > 0 else 0.0
            previous = step
    return seconds
