"""Jump-step training windows over episodes, with return-to-go and normalisation.

A window starting at step k is x = (s_k, s_{k+M}, ..., s_{k+(H-1)M}); indices past the
end of k's episode repeat its last state (the plan "stops"), as in the reference planner.
The critic target is the discounted return-to-go from s_k to the end of the episode.
With `absorbing_end` the last state is treated as absorbing (its reward repeats forever),
matching the padding: for mazes a path that ends on the goal is worth staying there.
Batches are gathered with one vectorised index, no Python loop per sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from stp.data.episodes import DatasetError, Episodes
from stp.tasks import TimeoutTail


@dataclass
class Normalizer:
    """Per-dimension affine map of states to zero mean, unit variance."""

    mean: np.ndarray  # (obs_dim,)
    std: np.ndarray  # (obs_dim,)
    # (mean, std) as tensors per device, made once: planning normalises every step on it.
    _on_device: dict[torch.device, tuple[torch.Tensor, torch.Tensor]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @classmethod
    def fit(cls, observations: np.ndarray) -> Normalizer:
        mean = observations.mean(axis=0).astype(np.float32)
        std = observations.std(axis=0)
        # A (nearly) constant dimension is left unscaled: dividing by a tiny std would
        # blow any deviation at evaluation up by orders of magnitude.
        std = np.where(std < 1e-3, 1.0, std).astype(np.float32)
        return cls(mean, std)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self._tensors(x.device)
        return (x - mean) / std

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self._tensors(x.device)
        return x * std + mean

    def _tensors(self, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
        if device not in self._on_device:
            self._on_device[device] = (
                torch.as_tensor(self.mean, device=device),
                torch.as_tensor(self.std, device=device),
            )
        return self._on_device[device]

    def state_dict(self) -> dict[str, list[float]]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_state_dict(cls, state: dict[str, list[float]]) -> Normalizer:
        return cls(np.asarray(state["mean"], np.float32), np.asarray(state["std"], np.float32))


@dataclass
class PlanCoordinates:
    """The space the shortcut model's flow runs in: the normalised states themselves
    (`scale` None, the paper's), or each token j >= 1 as its move from token 0, s_k,
    divided by that move's std in the data (`scale` (H, obs_dim), row 0 unused).

    A plan's near tokens move little from s_k: 0.2 std per dim four steps on in the
    Kitchen, against the flow's unit noise. Relative coordinates give every token's
    move unit scale, so the first subgoal, the one h executes, is learnt as finely as
    the far ones. Token 0 stays s_k in both: sampling holds it there.
    """

    scale: np.ndarray | None = None
    _on_device: dict[torch.device, torch.Tensor] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @classmethod
    def fit(cls, dataset: WindowDataset, max_windows: int = 100_000) -> PlanCoordinates:
        """Each token's move std over up to `max_windows` evenly spaced windows."""
        starts = torch.from_numpy(np.linspace(0, len(dataset) - 1, min(len(dataset), max_windows)))
        windows = dataset.windows_at(starts.long()).double()
        std = (windows[:, 1:] - windows[:, :1]).std(dim=0).numpy()
        std = np.where(std < 1e-3, 1.0, std)  # a dim that never moves is left unscaled
        return cls(np.concatenate([np.ones_like(std[:1]), std]).astype(np.float32))

    def to_flow(self, plans: torch.Tensor, origin: torch.Tensor | None = None) -> torch.Tensor:
        """Normalised plans (B, H, D) -> the flow's coordinates, the moves measured from
        `origin` (B, D) and token 0 set to it (default: each plan's own token 0)."""
        if self.scale is None:
            return plans
        start = plans[:, :1] if origin is None else origin[:, None]
        moves = (plans[:, 1:] - start) / self._tensor(plans.device)[1:]
        return torch.cat([start, moves], dim=1)

    def from_flow(self, flow: torch.Tensor) -> torch.Tensor:
        """The flow's coordinates (B, H, D) -> normalised plans."""
        if self.scale is None:
            return flow
        states = flow[:, :1] + flow[:, 1:] * self._tensor(flow.device)[1:]
        return torch.cat([flow[:, :1], states], dim=1)

    def _tensor(self, device: torch.device) -> torch.Tensor:
        if device not in self._on_device:
            self._on_device[device] = torch.as_tensor(self.scale, device=device)
        return self._on_device[device]

    def state_dict(self) -> dict[str, list[list[float]] | None]:
        return {"scale": None if self.scale is None else self.scale.tolist()}

    @classmethod
    def from_state_dict(cls, state: dict | None) -> PlanCoordinates:
        """None (a checkpoint without the entry) is absolute."""
        scale = None if state is None else state.get("scale")
        return cls(None if scale is None else np.asarray(scale, np.float32))


@dataclass
class ReturnScaler:
    """Min-max map of returns to [-1, 1], so lambda_fea means the same on every task."""

    low: float
    high: float

    def scale(self, returns: torch.Tensor) -> torch.Tensor:
        return 2.0 * (returns - self.low) / max(self.high - self.low, 1e-8) - 1.0

    def state_dict(self) -> dict[str, float]:
        return {"low": self.low, "high": self.high}

    @classmethod
    def from_state_dict(cls, state: dict[str, float]) -> ReturnScaler:
        return cls(float(state["low"]), float(state["high"]))


def critic_rewards(
    episodes: Episodes, reward_shift: float = 0.0, terminal_penalty: float = 0.0
) -> np.ndarray:
    """(N,) the rewards the critics learn from: shifted, and penalised on terminal steps."""
    rewards = episodes.rewards.astype(np.float64) + reward_shift
    rewards[episodes.terminals] += terminal_penalty
    return rewards


def returns_to_go(
    episodes: Episodes,
    discount: float,
    absorbing_end: bool = False,
    terminal_penalty: float = 0.0,
    reward_shift: float = 0.0,
    timeout_tail: TimeoutTail = "none",
) -> np.ndarray:
    """(N,) R_k = sum_h gamma^h r_{k+h} to the episode's end (plus the absorbing tail).

    `terminal_penalty` is added to the reward of every terminal step (a fallen robot),
    so the critic ranks plans that lead to a fall below those that do not.
    `reward_shift` is added to every reward: Diffusion Veteran's maze target is
    reward - 1 with gamma = 1, minus the steps still to go, linear in the distance.
    `timeout_tail="mean"` continues an episode that ends without a terminal (timed out)
    at its own mean reward, r_mean / (1 - gamma): a window late in a run is then not
    worth less for being late, which the state alone cannot tell the critic.
    """
    if timeout_tail not in ("none", "mean"):
        raise ValueError(f"timeout_tail must be 'none' or 'mean', got {timeout_tail!r}")
    rtg = np.zeros(episodes.num_transitions, dtype=np.float64)
    rewards = critic_rewards(episodes, reward_shift, terminal_penalty)
    for start, length in zip(episodes.starts, episodes.lengths, strict=False):
        end = start + length
        tail = 0.0
        timed_out = not episodes.terminals[end - 1] and discount < 1.0
        if absorbing_end and timed_out:
            # Value of the absorbing state after the last step: r_last / (1 - gamma).
            tail = rewards[end - 1] / (1.0 - discount)
        elif timeout_tail == "mean" and timed_out:
            tail = rewards[start:end].mean() / (1.0 - discount)
        running = tail
        for i in range(end - 1, start - 1, -1):
            running = rewards[i] + discount * running
            rtg[i] = running
    return rtg


@dataclass
class WindowBatch:
    """One training batch; states are normalised."""

    windows: torch.Tensor  # (B, H, obs_dim) clean jump-step windows x_1
    returns: torch.Tensor  # (B,) critic targets scaled to [-1, 1]
    id_states: torch.Tensor  # (B_id, obs_dim) s_k for inverse dynamics
    id_next_states: torch.Tensor  # (B_id, obs_dim) s_{k+M}
    id_actions: torch.Tensor  # (B_id, act_dim) a_k (not normalised)


class WindowDataset:
    """Samples jump-step windows, critic targets and inverse-dynamics tuples."""

    def __init__(
        self,
        episodes: Episodes,
        horizon: int,
        stride: int,
        discount: float,
        absorbing_end: bool = False,
        normalizer: Normalizer | None = None,
        return_scaler: ReturnScaler | None = None,
        terminal_penalty: float = 0.0,
        reward_shift: float = 0.0,
        rest_dims: tuple[int, ...] = (),
        id_episodes: Episodes | None = None,
        timeout_tail: TimeoutTail = "none",
    ):
        """`rest_dims` (e.g. a maze's velocity dims) are zeroed in the padding tokens past an
        episode's end, so a plan that reaches the end holds its last position at rest.

        `id_episodes` (default: `episodes`) give the inverse-dynamics tuples and the state
        statistics: AntMaze plans learn from goal-reaching episodes only, while acting is
        learnt from every step of the file.
        """
        if horizon < 2 or stride < 1:
            raise ValueError(f"need horizon H >= 2 and stride M >= 1, got H={horizon} M={stride}")
        longest = int(episodes.lengths.max())
        if longest <= stride:
            raise DatasetError(
                f"{episodes.source}: H={horizon}, M={stride} fit no episode: the longest "
                f"has {longest} steps but stride M needs at least {stride + 1}; lower --stride"
            )
        self.horizon = horizon
        self.stride = stride
        self.obs_dim = episodes.obs_dim
        self.action_dim = episodes.action_dim
        steps = episodes if id_episodes is None else id_episodes
        if steps.obs_dim != episodes.obs_dim or steps.action_dim != episodes.action_dim:
            raise DatasetError(
                f"{steps.source}: inverse-dynamics episodes have {steps.obs_dim}-dim states "
                f"and {steps.action_dim}-dim actions, the plans' {episodes.obs_dim} and "
                f"{episodes.action_dim}; pass episodes of the same task"
            )
        self.normalizer = normalizer or Normalizer.fit(steps.observations)
        self.plan_coordinates = PlanCoordinates()  # absolute; training_windows may fit it
        rtg = returns_to_go(
            episodes, discount, absorbing_end, terminal_penalty, reward_shift, timeout_tail
        )
        self.return_scaler = return_scaler or ReturnScaler(float(rtg.min()), float(rtg.max()))
        n = episodes.num_transitions
        ends = episodes.starts + episodes.lengths - 1
        last = np.repeat(ends, episodes.lengths)
        states, pad = episodes.observations, last
        if rest_dims:
            # One extra row per episode: its last state at rest, used only as padding.
            rest = episodes.observations[ends].copy()
            rest[:, list(rest_dims)] = 0.0
            states = np.concatenate([states, rest])
            pad = n + np.repeat(np.arange(episodes.num_episodes), episodes.lengths)
        # Tensors gathered from at every batch.
        self._num_steps = n
        self._states = self.normalizer.normalize(torch.from_numpy(states))
        self._actions = torch.from_numpy(episodes.actions)
        self._returns = self.return_scaler.scale(torch.from_numpy(rtg)).float()
        self._episode_last = torch.from_numpy(last)  # (N,) last index of each step's episode
        self._pad_index = torch.from_numpy(pad)  # (N,) row that pads windows past the end
        self._offsets = torch.arange(horizon) * stride  # (H,)
        if id_episodes is None:
            self._id_states, self._id_actions, id_last = self._states, self._actions, last
        else:
            self._id_states = self.normalizer.normalize(torch.from_numpy(steps.observations))
            self._id_actions = torch.from_numpy(steps.actions)
            id_last = np.repeat(steps.starts + steps.lengths - 1, steps.lengths)
        self._id_shared = id_episodes is None
        # Inverse dynamics needs s_{k+M} inside k's episode.
        self._id_steps = torch.from_numpy(
            np.flatnonzero(np.arange(len(id_last)) + stride <= id_last)
        )

    def __len__(self) -> int:
        return self._num_steps

    def to(self, device: torch.device | str) -> WindowDataset:
        """Move the gathered-from tensors to `device`, so batches are drawn there (with a
        generator on the same device) and no batch is ever copied from the host."""
        tensors = ("_states", "_actions", "_returns", "_episode_last", "_pad_index", "_offsets")
        for name in (*tensors, "_id_steps"):
            setattr(self, name, getattr(self, name).to(device))
        if self._id_shared:
            self._id_states, self._id_actions = self._states, self._actions
        else:
            self._id_states = self._id_states.to(device)
            self._id_actions = self._id_actions.to(device)
        return self

    def window_indices(self, starts: torch.Tensor) -> torch.Tensor:
        """(B,) window starts -> (B, H) state rows; past the episode's end, its padding row."""
        index = starts[:, None] + self._offsets
        past = index > self._episode_last[starts][:, None]
        return torch.where(past, self._pad_index[starts][:, None], index)

    def windows_at(self, starts: torch.Tensor) -> torch.Tensor:
        """(B,) window starts -> their normalised windows (B, H, obs_dim)."""
        return self._states[self.window_indices(starts.to(self._states.device))]

    def sample(
        self, batch_size: int, generator: torch.Generator, id_batch_size: int | None = None
    ) -> WindowBatch:
        """`batch_size` windows and `id_batch_size` (default: as many) inverse-dynamics
        tuples, each drawn uniformly with replacement."""
        device = self._states.device
        starts = torch.randint(len(self), (batch_size,), generator=generator, device=device)
        windows = self.windows_at(starts)
        tuples = id_batch_size or batch_size
        pick = torch.randint(len(self._id_steps), (tuples,), generator=generator, device=device)
        k = self._id_steps[pick]
        return WindowBatch(
            windows=windows,
            returns=self._returns[starts],
            id_states=self._id_states[k],
            id_next_states=self._id_states[k + self.stride],
            id_actions=self._id_actions[k],
        )
