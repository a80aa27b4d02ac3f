"""D4RL-normalised scores with mean and standard error over episodes."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from stp.tasks import TaskSpec


@dataclass
class ScoreSummary:
    task: str
    episodes: int
    score_mean: float  # D4RL-normalised score (x100), mean over episodes
    score_sem: float  # its standard error (sample std / sqrt(n))
    return_mean: float  # raw sum of rewards, mean over episodes
    return_sem: float
    # Share of episodes whose env reported success (mazes: reached the goal); None where
    # the env reports none (TaskSpec.reports_success: locomotion, kitchen).
    success_rate: float | None

    def to_dict(self) -> dict:
        return asdict(self)


def standard_error(values: np.ndarray) -> float:
    return float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else 0.0


def summarize(task: TaskSpec, returns: np.ndarray, successes: np.ndarray) -> ScoreSummary:
    """Standard D4RL protocol: the score of an episode is its plain sum of rewards."""
    scores = np.array([task.normalize_score(r) for r in returns])
    return ScoreSummary(
        task=task.name,
        episodes=len(returns),
        score_mean=float(scores.mean()),
        score_sem=standard_error(scores),
        return_mean=float(returns.mean()),
        return_sem=standard_error(returns),
        success_rate=float(np.mean(successes)) if task.reports_success else None,
    )


def format_table(rows: list[tuple[str, ScoreSummary]]) -> str:
    """A Markdown table, one row per (label, summary)."""
    lines = [
        "| variant | task | episodes | normalised score | return | success |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for label, s in rows:
        success = "n/a" if s.success_rate is None else f"{100 * s.success_rate:.0f}%"
        lines.append(
            f"| {label} | {s.task} | {s.episodes} | {s.score_mean:.1f} ± {s.score_sem:.1f} "
            f"| {s.return_mean:.1f} ± {s.return_sem:.1f} | {success} |"
        )
    return "\n".join(lines)
