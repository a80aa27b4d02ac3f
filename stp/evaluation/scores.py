"""Normalised scores with mean and standard error over episodes, under two maze protocols.

Every task gets D4RL's standard score: the plain sum of an episode's rewards, normalised
as 100 * (R - R_random) / (R_expert - R_random). Mazes also get the score Diffusion
Veteran's maze2d pipeline (the pipeline STP's paper builds on) reports:
`finished |= (reward == 1); ep_reward += finished`, i.e. every step from the first
arrival at the goal on counts as rewarded, whether the agent stays or not. It is more
lenient, and it is the one the paper's Maze2D numbers compare with.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from stp.tasks import TaskSpec

D4RL_PROTOCOL = "d4rl: normalised plain sum of rewards per episode"
STICKY_PROTOCOL = "sticky: every step from the first arrival counts as rewarded (DV's maze2d)"


@dataclass
class ScoreSummary:
    task: str
    episodes: int
    # D4RL-normalised score (x100) of the plain sum, mean over episodes (the raw return
    # where the task has no reference returns: `normalized` False)
    score_mean: float
    score_sem: float  # its standard error (sample std / sqrt(n))
    return_mean: float  # raw sum of rewards, mean over episodes
    return_sem: float
    # Share of episodes whose env reported success (mazes: reached the goal); None where
    # the env reports none (TaskSpec.reports_success: locomotion, kitchen).
    success_rate: float | None
    # Mazes: the "after first arrival" score (STICKY_PROTOCOL), normalised the same way.
    sticky_score_mean: float | None = None
    sticky_score_sem: float | None = None
    normalized: bool = True  # False: a dataset without reference returns, scored raw

    def to_dict(self) -> dict:
        return asdict(self)


def standard_error(values: np.ndarray) -> float:
    return float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else 0.0


def has_sticky_protocol(task: TaskSpec) -> bool:
    return task.domain == "maze2d"


def sticky_returns(rewards: np.ndarray) -> np.ndarray:
    """(episodes, T) per-step rewards -> (episodes,) steps from the first reward of 1 on."""
    arrived = np.maximum.accumulate(rewards >= 1.0, axis=1)
    return arrived.sum(axis=1).astype(np.float64)


def summarize(task: TaskSpec, rewards: np.ndarray, successes: np.ndarray) -> ScoreSummary:
    """Scores of episodes from their (episodes, T) per-step rewards, both protocols for mazes."""
    rewards = np.asarray(rewards, dtype=np.float64)
    returns = rewards.sum(axis=1)
    scores = np.array([task.normalize_score(r) for r in returns])
    summary = ScoreSummary(
        task=task.name,
        episodes=len(returns),
        score_mean=float(scores.mean()),
        score_sem=standard_error(scores),
        return_mean=float(returns.mean()),
        return_sem=standard_error(returns),
        success_rate=float(np.mean(successes)) if task.reports_success else None,
        normalized=task.normalized,
    )
    if has_sticky_protocol(task):
        sticky = np.array([task.normalize_score(r) for r in sticky_returns(rewards)])
        summary.sticky_score_mean = float(sticky.mean())
        summary.sticky_score_sem = standard_error(sticky)
    return summary


def format_table(rows: list[tuple[str, ScoreSummary]]) -> str:
    """A Markdown table, one row per (label, summary); mazes get both protocols' scores."""
    sticky = any(s.sticky_score_mean is not None for _, s in rows)
    header = "| variant | task | episodes | D4RL score (plain sum) |"
    header += " after-first-arrival score |" if sticky else ""
    lines = [
        header + " return | success |",
        "| --- " * (7 if sticky else 6) + "|",
    ]
    for label, s in rows:
        success = "n/a" if s.success_rate is None else f"{100 * s.success_rate:.0f}%"
        raw = "" if s.normalized else " (raw return: no reference returns)"
        score = f"{s.score_mean:.1f} ± {s.score_sem:.1f}{raw}"
        line = f"| {label} | {s.task} | {s.episodes} | {score} |"
        if sticky:
            line += (
                " n/a |"
                if s.sticky_score_mean is None
                else f" {s.sticky_score_mean:.1f} ± {s.sticky_score_sem:.1f} |"
            )
        lines.append(line + f" {s.return_mean:.1f} ± {s.return_sem:.1f} | {success} |")
    return "\n".join(lines)
