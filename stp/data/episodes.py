"""One in-memory representation of an offline dataset, whatever file it came from.

Episodes are stored concatenated, D4RL style: step i holds observation s_i, action a_i,
reward r_i = r(s_i, a_i) and whether the episode ended in a terminal state after it.
`starts` and `lengths` cut the arrays into episodes. Every reader builds one of these,
and its checks run once here, so bad data is refused the same way from any format.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

# Larger magnitudes are corruption or wrong units (states, actions and rewards of the
# paper's tasks stay far below), and they overflow float32 statistics.
MAX_MAGNITUDE = 1e6


class DatasetError(ValueError):
    """A dataset file is missing, malformed or holds values we cannot train on."""


@dataclass(frozen=True)
class Episodes:
    """Concatenated episodes. Arrays share their first dimension N (total steps)."""

    observations: np.ndarray  # (N, obs_dim) float32
    actions: np.ndarray  # (N, act_dim) float32
    rewards: np.ndarray  # (N,) float32
    terminals: np.ndarray  # (N,) bool: the episode ended in a terminal state after step i
    starts: np.ndarray  # (E,) int64: index of each episode's first step
    lengths: np.ndarray  # (E,) int64: steps in each episode
    source: str = "<memory>"  # where the data came from, named in error messages

    def __post_init__(self) -> None:
        n = len(self.observations)
        for key in ("observations", "actions"):
            array = getattr(self, key)
            if array.ndim != 2:
                raise DatasetError(
                    f"{self.source}: '{key}' must be 2-D (steps, dim), got shape {array.shape}"
                )
        for key in ("actions", "rewards", "terminals"):
            if len(getattr(self, key)) != n:
                raise DatasetError(
                    f"{self.source}: '{key}' has {len(getattr(self, key))} rows but "
                    f"'observations' has {n}; every per-step array needs one row per step"
                )
        for key in ("observations", "actions", "rewards"):
            array = getattr(self, key)
            bad = ~np.isfinite(array)
            if bad.any():
                row = int(np.argwhere(bad)[0][0])
                raise DatasetError(
                    f"{self.source}: '{key}' holds {int(bad.sum())} NaN/inf values "
                    f"(first at row {row}); clean or drop those steps before training"
                )
            huge = np.abs(array) > MAX_MAGNITUDE
            if huge.any():
                row = int(np.argwhere(huge)[0][0])
                raise DatasetError(
                    f"{self.source}: '{key}' holds values up to {float(np.abs(array).max()):.3g} "
                    f"(first beyond {MAX_MAGNITUDE:g} at row {row}), which no state, action or "
                    "reward of these tasks reaches; check the file's units or corruption"
                )
        if len(self.starts) != len(self.lengths) or int(self.lengths.sum()) != n:
            raise DatasetError(f"{self.source}: episode boundaries do not cover the {n} steps")
        if n == 0:
            raise DatasetError(f"{self.source}: the dataset holds no steps")

    @property
    def num_transitions(self) -> int:
        return len(self.observations)

    @property
    def num_episodes(self) -> int:
        return len(self.starts)

    @property
    def obs_dim(self) -> int:
        return self.observations.shape[1]

    @property
    def action_dim(self) -> int:
        return self.actions.shape[1]

    def fingerprint(self) -> str:
        """A short hash of the steps, so a resumed run can tell that its data changed."""
        digest = hashlib.blake2b(digest_size=8)
        for array in (self.observations, self.actions, self.rewards, self.terminals):
            digest.update(np.ascontiguousarray(array).tobytes())
        return digest.hexdigest()

    def episode_ends(self) -> np.ndarray:
        """(N,) bool: True on each episode's last step (the `episode_ends` of from_flat)."""
        ends = np.zeros(self.num_transitions, dtype=bool)
        ends[self.starts + self.lengths - 1] = True
        return ends

    def to_d4rl_arrays(self) -> dict[str, np.ndarray]:
        """The flat D4RL layout `from_flat` reads: an episode's last step that is not
        terminal is a timeout, so writing and reading back keeps every boundary."""
        return {
            "observations": self.observations,
            "actions": self.actions,
            "rewards": self.rewards,
            "terminals": self.terminals,
            "timeouts": self.episode_ends() & ~self.terminals,
        }

    @classmethod
    def from_flat(
        cls,
        observations: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        terminals: np.ndarray,
        episode_ends: np.ndarray,
        source: str = "<memory>",
    ) -> Episodes:
        """Build from per-step arrays; `episode_ends[i]` is True on an episode's last step.

        The last step always closes an episode, so a trailing episode without a
        terminal or timeout flag is kept (d3rlpy drops it silently).
        """
        n = len(observations)
        ends = np.asarray(episode_ends, dtype=bool).reshape(-1).copy()
        terminals = np.asarray(terminals, dtype=bool).reshape(-1)
        if len(ends) != n:
            raise DatasetError(
                f"{source}: episode-end flags have {len(ends)} rows but 'observations' has {n}"
            )
        ends |= terminals[:n] if len(terminals) == n else False
        if n:
            ends[-1] = True
        last = np.flatnonzero(ends)
        starts = (
            np.concatenate([[0], last[:-1] + 1]).astype(np.int64) if n else np.zeros(0, np.int64)
        )
        lengths = (last + 1 - starts).astype(np.int64)
        return cls(
            observations=np.asarray(observations, dtype=np.float32),
            actions=np.asarray(actions, dtype=np.float32),
            rewards=np.asarray(rewards, dtype=np.float32).reshape(-1),
            terminals=terminals.copy(),
            starts=starts,
            lengths=lengths,
            source=source,
        )

    @classmethod
    def concatenate(cls, parts: list[Episodes], source: str) -> Episodes:
        """Join several episode sets into one (for example Minari's per-episode groups)."""
        if not parts:
            raise DatasetError(f"{source}: no episodes found")
        offsets = np.cumsum([0] + [p.num_transitions for p in parts[:-1]])
        return cls(
            observations=np.concatenate([p.observations for p in parts]),
            actions=np.concatenate([p.actions for p in parts]),
            rewards=np.concatenate([p.rewards for p in parts]),
            terminals=np.concatenate([p.terminals for p in parts]),
            starts=np.concatenate([p.starts + o for p, o in zip(parts, offsets, strict=False)]),
            lengths=np.concatenate([p.lengths for p in parts]),
            source=source,
        )
