"""How a locomotion behaviour policy is trained: a CLI option group, parsed without torch."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class BehaviourConfig:
    """How the behaviour policy of a locomotion robot is trained."""

    target_score: float = 40.0  # stop SAC at the first evaluation with this normalised score
    # Evaluate the stop rule with the policy's mean action; its sampled actions (used to
    # collect the data) score lower while SAC's entropy is still high.
    eval_deterministic: bool = True
    max_sac_steps: int = 1_000_000  # SAC environment steps at most (the policy at the end is kept)
    eval_every: int = 5_000  # SAC steps between evaluations of the stop rule
    eval_episodes: int = 5  # episodes per evaluation of the stop rule
    learning_starts: int = 10_000  # uniformly random steps before SAC updates (RL Zoo value)
    checkpoint_every: int = 25_000  # SAC steps between saves of the unfinished run (resumable)
