"""Train a run's state value V(s) by TD(0), after the run: the optional fourth network.

`stp train-value RUN_DIR` learns V(s) on the same data, normalisation, rewards and
discount as the run's critic (its reward shift and terminal penalty included), by TD(0)
against a slow target copy, as Diffusion Veteran learns the value it ranks locomotion
plans with. `stp evaluate RUN_DIR --ranking state-value` then scores each candidate by
the sum of V over its planned states (models/state_value.py). It is written to
RUN_DIR/state_value.pt, atomically every `checkpoint_every` steps, and an interrupted
training resumes from there when the same command is run again.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from stp.atomic import atomic_write
from stp.data.episodes import Episodes
from stp.data.windows import Normalizer, critic_rewards
from stp.models.state_value import StateValue
from stp.objectives.state_value import td_loss
from stp.runs.checkpoint import CheckpointError, load_checkpoint
from stp.runs.config import run_task
from stp.runs.run_dir import RunPaths, read_config
from stp.runs.state_value_file import read_state_value, state_value_path
from stp.training.run_lock import run_lock
from stp.training.state_value_config import StateValueConfig


@dataclass
class Transitions:
    """(s, r, s', terminal) of every step that has a successor or ends in a terminal."""

    states: torch.Tensor  # (N, obs_dim) every step's normalised state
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
            rewards=torch.from_numpy(rewards).float(),
            terminals=torch.from_numpy(episodes.terminals.astype(bool)),
            usable=torch.from_numpy(usable),
        )

    def sample(
        self, batch_size: int, generator: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(states, rewards, next states, terminals) of `batch_size` transitions."""
        pick = torch.randint(len(self.usable), (batch_size,), generator=generator)
        i = self.usable[pick]
        j = torch.clamp(i + 1, max=len(self.states) - 1)  # a terminal's s' is not used
        return self.states[i], self.rewards[i], self.states[j], self.terminals[i]


def train_state_value(run_dir: Path, config: StateValueConfig, progress: bool = True) -> Path:
    """Train (or resume, or keep when done) RUN_DIR's V(s); returns state_value.pt's path."""
    from stp.training.trainer import training_episodes  # the run's own data loading

    run_dir = Path(run_dir)
    paths = RunPaths(run_dir)
    out = state_value_path(run_dir)
    saved = checked_saved(out, config)
    if saved is not None and saved["step"] >= config.steps:  # no lock: a busy run can use it
        return out
    with run_lock(run_dir):
        run_config = read_config(run_dir)
        saved = checked_saved(out, config)  # again: another process may have written it since
        if saved is not None and saved["step"] >= config.steps:
            return out
        run = load_checkpoint(paths.last)  # its normaliser and data fingerprint
        if not run_config.discount < 1.0:
            raise ValueError(
                f"{run_dir} was trained with discount {run_config.discount:g}; TD(0) needs a "
                "discount below 1 (a run of this task ranks with its critic)"
            )
        task = run_task(run_config)
        _, episodes = training_episodes(task, run_config.data)
        normalizer = Normalizer.from_state_dict(run["normalizer"])
        data = Transitions.of(episodes, normalizer, run_config.reward_shift, task.terminal_penalty)
        torch.manual_seed(config.seed)
        value = StateValue(data.states.shape[1], config.hidden, config.layers)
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
        tick = time.perf_counter()
        discount = run_config.discount
        bar = tqdm(range(step, config.steps), initial=step, total=config.steps,
                   desc=f"train V(s) {task.name}", disable=not progress)  # fmt: skip
        for step in bar:
            batch = data.sample(config.batch_size, generator)
            loss = td_loss(value, target, *batch, discount, config.expectile)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            with torch.no_grad():
                for p, q in zip(value.parameters(), target.parameters(), strict=True):
                    q.lerp_(p, 1.0 - config.target_decay)
            done = step + 1
            if done % 100 == 0:
                bar.set_postfix(td=f"{loss.item():.3g}")
            if done % config.checkpoint_every == 0 or done == config.steps:
                payload = {
                    "config": dataclasses.asdict(config),
                    "step": done,
                    "seconds": seconds + time.perf_counter() - tick,  # training time so far
                    "obs_dim": data.states.shape[1],
                    "run_data_fingerprint": run["meta"]["data_fingerprint"],
                    "value": value.state_dict(),
                    "target": target.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "generator": generator.get_state(),
                }
                atomic_write(out, functools.partial(torch.save, payload))
    return out


def checked_saved(path: Path, config: StateValueConfig) -> dict[str, Any] | None:
    """The V saved at `path` (written atomically, so it can be read while another process
    trains), refused if trained under other settings than `config`; None if there is none."""
    if not path.exists():
        return None
    saved = read_state_value(path)
    check_same_training(path, saved, config)
    return saved


def check_same_training(path: Path, saved: dict[str, Any], config: StateValueConfig) -> None:
    """A saved V is continued (or kept) only under the settings it was trained with (its
    length and how often it is written may change)."""
    wanted, default = dataclasses.asdict(config), dataclasses.asdict(StateValueConfig())
    # A setting the file does not name was added later: it was trained at its default.
    had = {k: saved["config"].get(k, default[k]) for k in wanted}
    free = ("steps", "checkpoint_every")
    differ = sorted(k for k in wanted if k not in free and had[k] != wanted[k])
    if differ:
        raise CheckpointError(
            f"{path} was trained with other {', '.join(differ)}; pass the same options to "
            "continue it, or delete it to train a new one"
        )
