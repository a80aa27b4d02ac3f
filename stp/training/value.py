"""Train a run's value after the run, the optional fourth network: V(s) by TD(0), or
IQL's Q(s, a) with `--kind action`.

`stp train-value RUN_DIR` learns V(s) on the same data, normalisation, rewards and
discount as the run's critic (its reward shift and terminal penalty included), by TD(0)
against a slow target copy, as Diffusion Veteran learns the value it ranks locomotion
plans with; `stp evaluate RUN_DIR --ranking state-value` then scores each candidate by
the sum of V over its planned states (models/state_value.py). `--kind action` learns
Q(s, a) and V(s) by IQL on the same transitions and rewards, with IQL's discount (0.99)
and reward scale (1000 over the spread of the episodes' returns); `--ranking
action-value` then scores each candidate by Q of the action its first stride gives
(models/action_value.py). The value is written to RUN_DIR/<kind>_value.pt, atomically
every `checkpoint_every` steps, and an interrupted training resumes from there when the
same command is run again.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np
import torch
from tqdm import tqdm

from stp.atomic import atomic_write
from stp.data.episodes import Episodes
from stp.data.windows import Normalizer, critic_rewards
from stp.models.action_value import ActionValue
from stp.objectives.action_value import iql_loss
from stp.objectives.state_value import td_loss
from stp.runs.checkpoint import CheckpointError, load_checkpoint
from stp.runs.config import run_task
from stp.runs.run_dir import RunPaths, read_config
from stp.runs.value_file import build_value, read_value, value_path
from stp.training.run_lock import run_lock
from stp.training.value_config import ValueConfig

IQL_DISCOUNT = 0.99  # the action value's gamma (IQL's), whatever the run's critic uses
IQL_RETURN_SPREAD = 1000.0  # IQL scales rewards so the episodes' returns span this much


class TransitionBatch(NamedTuple):
    states: torch.Tensor  # (B, obs_dim)
    actions: torch.Tensor  # (B, action_dim)
    rewards: torch.Tensor  # (B,)
    next_states: torch.Tensor  # (B, obs_dim); a terminal's is not used
    terminals: torch.Tensor  # (B,) bool


@dataclass
class Transitions:
    """(s, a, r, s', terminal) of every step that has a successor or ends in a terminal."""

    states: torch.Tensor  # (N, obs_dim) every step's normalised state
    actions: torch.Tensor  # (N, action_dim) every step's action
    rewards: torch.Tensor  # (N,) the critic's rewards (shift and terminal penalty added)
    terminals: torch.Tensor  # (N,) bool
    usable: torch.Tensor  # (U,) steps whose TD target is defined

    @classmethod
    def of(
        cls,
        episodes: Episodes,
        normalizer: Normalizer,
        reward_shift: float = 0.0,
        terminal_penalty: float = 0.0,
    ) -> Transitions:
        last = np.zeros(episodes.num_transitions, dtype=bool)
        last[episodes.starts + episodes.lengths - 1] = True
        # A timed-out episode's last step has no next state in the file: it gives no target.
        usable = np.flatnonzero(~last | episodes.terminals)
        rewards = critic_rewards(episodes, reward_shift, terminal_penalty)
        return cls(
            states=normalizer.normalize(torch.from_numpy(episodes.observations)).float(),
            actions=torch.from_numpy(episodes.actions).float(),
            rewards=torch.from_numpy(rewards).float(),
            terminals=torch.from_numpy(episodes.terminals.astype(bool)),
            usable=torch.from_numpy(usable),
        )

    def sample(self, batch_size: int, generator: torch.Generator) -> TransitionBatch:
        """`batch_size` transitions drawn uniformly."""
        pick = torch.randint(len(self.usable), (batch_size,), generator=generator)
        i = self.usable[pick]
        j = torch.clamp(i + 1, max=len(self.states) - 1)
        return TransitionBatch(
            self.states[i], self.actions[i], self.rewards[i], self.states[j], self.terminals[i]
        )


def return_spread_scale(episodes: Episodes, rewards: np.ndarray) -> float:
    """IQL's locomotion reward scale: IQL_RETURN_SPREAD over (best - worst episode return)."""
    returns = np.add.reduceat(rewards, episodes.starts)
    spread = float(returns.max() - returns.min())
    return IQL_RETURN_SPREAD / spread if spread > 0 else 1.0


def train_value(run_dir: Path, config: ValueConfig, progress: bool = True) -> Path:
    """Train (or resume, or keep when done) RUN_DIR's value of `config.kind`; returns its
    file's path."""
    from stp.training.trainer import training_episodes  # the run's own data loading

    run_dir = Path(run_dir)
    paths = RunPaths(run_dir)
    out = value_path(run_dir, config.kind)
    saved = checked_saved(out, config)
    if saved is not None and saved["step"] >= config.steps:  # no lock: a busy run can use it
        return out
    with run_lock(run_dir):
        run_config = read_config(run_dir)
        saved = checked_saved(out, config)  # again: another process may have written it since
        if saved is not None and saved["step"] >= config.steps:
            return out
        run = load_checkpoint(paths.last)  # its normaliser and data fingerprint
        action = config.kind == "action"
        discount = IQL_DISCOUNT if action else run_config.discount
        if not action and not discount < 1.0:
            raise ValueError(
                f"{run_dir} was trained with discount {run_config.discount:g}; TD(0) needs a "
                "discount below 1 (a run of this task ranks with its critic)"
            )
        task = run_task(run_config)
        _, episodes = training_episodes(task, run_config.data)
        normalizer = Normalizer.from_state_dict(run["normalizer"])
        data = Transitions.of(episodes, normalizer, run_config.reward_shift, task.terminal_penalty)
        scale = return_spread_scale(episodes, data.rewards.double().numpy()) if action else 1.0
        data.rewards *= scale
        torch.manual_seed(config.seed)
        obs_dim, action_dim = data.states.shape[1], data.actions.shape[1]
        value = build_value(config.kind, obs_dim, action_dim, dataclasses.asdict(config))
        target = copy.deepcopy(value).requires_grad_(False)
        optimizer = torch.optim.Adam(value.parameters(), lr=config.lr)
        generator = torch.Generator().manual_seed(config.seed)
        step, seconds = 0, 0.0
        if saved is not None:
            value.load_state_dict(saved["value"])
            target.load_state_dict(saved["target"])
            optimizer.load_state_dict(saved["optimizer"])
            generator.set_state(saved["generator"])
            step, seconds = saved["step"], saved["seconds"]
        expectile: float = config.expectile  # type: ignore[assignment]  # set by __post_init__

        def loss_of(b: TransitionBatch) -> torch.Tensor:
            if action:
                q, q_target = cast(ActionValue, value), cast(ActionValue, target)
                return iql_loss(q, q_target, *b, discount=discount, expectile=expectile)
            return td_loss(value, target, b.states, b.rewards, b.next_states, b.terminals,
                           discount, expectile)  # fmt: skip

        tick = time.perf_counter()
        name = "Q(s, a)" if action else "V(s)"
        bar = tqdm(range(step, config.steps), initial=step, total=config.steps,
                   desc=f"train {name} {task.name}", disable=not progress)  # fmt: skip
        for step in bar:
            loss = loss_of(data.sample(config.batch_size, generator))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            with torch.no_grad():
                for p, q in zip(value.parameters(), target.parameters(), strict=True):
                    q.lerp_(p, 1.0 - config.target_decay)
            done = step + 1
            if done % 100 == 0:
                bar.set_postfix(loss=f"{loss.item():.3g}")
            if done % config.checkpoint_every == 0 or done == config.steps:
                payload = {
                    "config": dataclasses.asdict(config),
                    "step": done,
                    "seconds": seconds + time.perf_counter() - tick,  # training time so far
                    "obs_dim": obs_dim,
                    "action_dim": action_dim,
                    "discount": discount,
                    "reward_scale": scale,
                    "run_data_fingerprint": run["meta"]["data_fingerprint"],
                    "value": value.state_dict(),
                    "target": target.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "generator": generator.get_state(),
                }
                atomic_write(out, functools.partial(torch.save, payload))
    return out


def checked_saved(path: Path, config: ValueConfig) -> dict[str, Any] | None:
    """The value saved at `path` (written atomically, so it can be read while another process
    trains), refused if trained under other settings than `config`; None if there is none."""
    if not path.exists():
        return None
    saved = read_value(path)
    check_same_training(path, saved, config)
    return saved


def check_same_training(path: Path, saved: dict[str, Any], config: ValueConfig) -> None:
    """A saved value is continued (or kept) only under the settings it was trained with (its
    length and how often it is written may change)."""
    wanted, default = dataclasses.asdict(config), dataclasses.asdict(ValueConfig())
    # A setting the file does not name was added later: it was trained at its default.
    had = {k: saved["config"].get(k, default[k]) for k in wanted}
    free = ("steps", "checkpoint_every")
    differ = sorted(k for k in wanted if k not in free and had[k] != wanted[k])
    if differ:
        raise CheckpointError(
            f"{path} was trained with other {', '.join(differ)}; pass the same options to "
            "continue it, or delete it to train a new one"
        )
