"""`stp evaluate`: score a run directory and write results (JSON, pictures) into it."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import torch

from stp.atomic import atomic_write
from stp.device import resolve_device
from stp.envs.layouts import task_layout
from stp.envs.maze import MAZE2D_STARTS
from stp.envs.rollout import rollout
from stp.evaluation.plots import plot_rollouts
from stp.evaluation.scores import (
    D4RL_PROTOCOL,
    STICKY_PROTOCOL,
    ScoreSummary,
    format_table,
    summarize,
)
from stp.evaluation.videos import check_video_support, video_bytes, write_videos
from stp.planning.config import PlannerConfig
from stp.planning.planner import STPPlanner
from stp.runs.run_dir import RunPaths, load_run
from stp.storage import check_writable


def evaluate_run(
    run_dir: Path,
    planner: PlannerConfig,
    episodes: int = 150,
    seed: int = 0,
    parallel: int = 50,
    plot: bool = True,
    progress: bool = True,
    announce: Callable[[str], object] | None = None,
    device: str | torch.device = "cpu",
    videos: int = 0,
) -> tuple[ScoreSummary, Path]:
    """Evaluate `run_dir`'s last checkpoint; returns the summary and the JSON file written.

    `announce` (e.g. `print`) gets the score table before anything is written, so a score
    is never lost to a failed write; the results folder is checked for writing first.
    `device` is where the planner runs (any device, whichever one trained the run).
    `videos` GIFs of the first episodes are written beside the JSON (videos.py).
    """
    if episodes < 1 or parallel < 1:
        raise ValueError(f"need --episodes >= 1 and --parallel >= 1, got {episodes}, {parallel}")
    if not 0 <= seed <= 2**32 - episodes:
        raise ValueError(
            f"need --seed in [0, 2^32 - episodes] (episode i resets with seed + i), got {seed}"
        )
    device = resolve_device(device)  # a wrong --device fails before anything is read
    run = load_run(Path(run_dir), device, value=planner.value_kind)
    out_dir = Path(run_dir) / "eval"
    # Fail before minutes of rollouts, not after, when results cannot be written.
    needed = results_bytes(episodes, plot) + video_bytes(videos)
    check_writable(out_dir, needed, what="evaluation results")
    probe = run.task.make_env()
    try:
        env_dim = gym.spaces.flatdim(probe.observation_space)
        if videos:
            check_video_support(probe)
    finally:
        probe.close()
    if env_dim != len(run.normalizer.mean):
        raise ValueError(
            f"{run_dir} was trained on {len(run.normalizer.mean)}-dim observations but "
            f"{run.task.env_id} gives {env_dim}; train on data from this environment"
        )
    planner = planner.resolve(run.task)
    check_memory(planner, min(parallel, episodes), run.horizon, len(run.normalizer.mean), device)
    label = planner.label()
    record = (0, run.task.episode_length // 4) if plot else ()

    planners: list[STPPlanner] = []

    def make_planner(first: int, action_space: gym.spaces.Box) -> STPPlanner:
        config = planner.from_episode(first)
        planners.append(STPPlanner(run, config, action_space.low, action_space.high))
        return planners[-1]

    result = rollout(
        run.task.make_env,
        run.task.episode_length,
        make_planner,
        episodes,
        seed,
        parallel,
        record,
        progress=progress,
        desc=f"evaluate {run.task.name}",
        record_episodes=videos,
    )
    summary = summarize(run.task, result.rewards, result.successes)
    out = RunPaths(Path(run_dir)).evaluation(label, run.step, episodes, seed)
    if announce is not None:
        announce(format_table([(out.stem, summary)]))
    payload = {
        **summary.to_dict(),
        "protocol": D4RL_PROTOCOL,
        **({"sticky_protocol": STICKY_PROTOCOL} if summary.sticky_score_mean is not None else {}),
        "planner": dataclasses.asdict(planner),
        # The value that ranked the plans (key state_value or action_value), when one did.
        **({f"{planner.value_kind}_value": run.value_settings} if run.value_settings else {}),
        "train_step": run.step,
        "seed": seed,
        **({"starts": MAZE2D_STARTS} if run.task.domain == "maze2d" else {}),
        "returns": result.returns.tolist(),
        "seconds_per_planner_call": result.policy_seconds / max(result.policy_calls, 1),
        # Ended episodes (AntMaze arrivals, falls) are not planned for: actions planned.
        "planned_actions": result.policy_actions,
        # Share of decisions at which every candidate touched a wall (the critic chose).
        "no_feasible_candidate_share": no_feasible_share(planners),
        "environments_per_call": min(parallel, episodes),
        "torch_threads": torch.get_num_threads(),  # results are repeatable per thread count
    }
    atomic_write(out, lambda tmp: tmp.write_text(json.dumps(payload, indent=2) + "\n"))
    layout = task_layout(run.task)
    if plot and layout is not None:
        plot_rollouts(
            layout,
            result.paths,
            result.recorded,
            plot_title(run.task.name, label, summary),
            out.with_suffix(".png"),
        )
    if videos:
        write_videos(run.task, result.recordings, out.with_suffix(""))
    return summary, out


def results_bytes(episodes: int, plot: bool) -> int:
    """A generous size of what an evaluation writes: its JSON (a return per episode) and
    its picture (maze pictures of 50 episodes measured 133-213 KB)."""
    return 4096 + 32 * episodes + (400_000 if plot else 0)


def no_feasible_share(planners: list[STPPlanner]) -> float | None:
    decisions = sum(p.decisions for p in planners)
    if not decisions:
        return None
    return sum(p.decisions_without_feasible for p in planners) / decisions


def plot_title(task: str, label: str, summary: ScoreSummary) -> str:
    title = f"{task} {label}: D4RL score {summary.score_mean:.1f}"
    if summary.sticky_score_mean is not None:
        title += f", after-first-arrival score {summary.sticky_score_mean:.1f}"
    return title


class EvaluationError(ValueError):
    """Evaluation cannot start: its results could not be written, or it would not fit."""


def check_memory(
    planner: PlannerConfig,
    environments: int,
    horizon: int,
    obs_dim: int,
    device: torch.device | None = None,
) -> None:
    """Refuse a candidate count whose plans alone would not fit in the device's memory
    (this machine's, or the GPU's when planning on CUDA)."""
    plans = environments * (planner.candidates or 1)
    needed = 4 * plans * horizon * obs_dim * 4  # float32 noise, start, plans and a copy
    if device is not None and device.type == "cuda":
        total, where = torch.cuda.get_device_properties(device).total_memory, f"{device}'s"
    else:
        total, where = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"), "this machine's"
    if needed > total // 2:
        raise EvaluationError(
            f"--candidates {planner.candidates} with --parallel {environments} needs about "
            f"{needed / 2**30:.0f} GiB for the candidate plans, more than half of {where} "
            f"{total / 2**30:.0f} GiB; lower --candidates or --parallel"
        )
