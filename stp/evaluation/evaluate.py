"""`stp evaluate`: score a run directory and write results (JSON, pictures) into it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from stp.envs.maze import MAZE_LAYOUTS
from stp.envs.rollout import rollout
from stp.evaluation.plots import plot_rollouts
from stp.evaluation.scores import D4RL_PROTOCOL, STICKY_PROTOCOL, ScoreSummary, summarize
from stp.planning.planner import PlannerConfig, STPPlanner
from stp.training.run_dir import load_run


def evaluate_run(
    run_dir: Path,
    planner: PlannerConfig,
    episodes: int = 150,
    seed: int = 0,
    parallel: int = 50,
    plot: bool = True,
    progress: bool = True,
) -> tuple[ScoreSummary, Path]:
    """Evaluate `run_dir`'s last checkpoint; returns the summary and the JSON file written."""
    if episodes < 1 or parallel < 1:
        raise ValueError(f"need --episodes >= 1 and --parallel >= 1, got {episodes}, {parallel}")
    run = load_run(Path(run_dir))
    probe = run.task.make_env()
    env_dim = probe.observation_space.shape[0]
    probe.close()
    if env_dim != len(run.normalizer.mean):
        raise ValueError(
            f"{run_dir} was trained on {len(run.normalizer.mean)}-dim observations but "
            f"{run.task.env_id} gives {env_dim}; train on data from this environment"
        )
    planner = planner.resolve(run.task)
    label = planner.label()
    record = (0, run.task.episode_length // 4) if plot else ()

    planners: list[STPPlanner] = []

    def make_planner(first: int, action_space) -> STPPlanner:
        # Episode i's sampling noise is seeded noise_seed + i, whatever the batching.
        config = dataclasses.replace(planner, noise_seed=planner.noise_seed + first)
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
    )
    summary = summarize(run.task, result.rewards, result.successes)
    out_dir = Path(run_dir) / "eval"
    out_dir.mkdir(parents=True, exist_ok=True)
    # Episodes and seed are in the name so a different evaluation never overwrites this one.
    out = out_dir / f"{label}-n{episodes}-seed{seed}.json"
    payload = {
        **summary.to_dict(),
        "protocol": D4RL_PROTOCOL,
        **({"sticky_protocol": STICKY_PROTOCOL} if summary.sticky_score_mean is not None else {}),
        "planner": dataclasses.asdict(planner),
        "train_step": run.step,
        "seed": seed,
        "returns": result.returns.tolist(),
        "seconds_per_planner_call": result.policy_seconds / max(result.policy_calls, 1),
        # Share of decisions at which every candidate touched a wall (the critic chose).
        "no_feasible_candidate_share": no_feasible_share(planners),
        "environments_per_call": min(parallel, episodes),
    }
    out.write_text(json.dumps(payload, indent=2) + "\n")
    if plot and run.task.domain == "maze2d" and run.task.maze:
        plot_rollouts(
            MAZE_LAYOUTS[run.task.maze],
            result.paths,
            result.recorded,
            plot_title(run.task.name, label, summary),
            out.with_suffix(".png"),
        )
    return summary, out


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
