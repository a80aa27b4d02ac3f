"""Resumable Stable-Baselines3 SAC runs: where an unfinished run keeps itself, and how it
continues.

Both SAC-trained policies (locomotion's behaviour policies, AntMaze's ant) train through
`learn_resumably`, which saves their record, replay buffer and model beside the final
policy every few thousand steps (`*.partial.*`), each atomically and the model last; a run
that was killed continues from its model's step, so a kill between two of the writes
leaves a buffer and record that are cut back to it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
from tqdm import tqdm

from stp.atomic import atomic_write

if TYPE_CHECKING:
    from stable_baselines3 import SAC


def partial_paths(policy_path: Path) -> tuple[Path, Path, Path]:
    """Where an unfinished training run keeps its model, replay buffer and record."""
    stem = policy_path.stem
    return (
        policy_path.with_name(f"{stem}.partial.zip"),
        policy_path.with_name(f"{stem}.partial-buffer.pkl"),
        policy_path.with_name(f"{stem}.partial.json"),
    )


def has_partial(policy_path: Path) -> bool:
    return all(path.is_file() for path in partial_paths(policy_path))


def load_partial(policy_path: Path, env: gym.Env) -> tuple[SAC, dict[str, Any]]:
    """The unfinished run's model with its replay buffer and record, all at the model's step.

    The buffer and record are written before the model, so after a kill they can be ahead
    of it: the buffer only ever appends (it holds the whole run), so it is cut to the
    model's step, and so are the record's evaluations. The stored episode is cut there,
    since `learn()` starts a fresh one on resume.
    """
    from stable_baselines3 import SAC

    partial_model, partial_buffer, partial_record = partial_paths(policy_path)
    model = SAC.load(partial_model, env=env, device="cpu")
    model.load_replay_buffer(partial_buffer)
    buffer = model.replay_buffer
    assert buffer is not None
    step = model.num_timesteps
    if buffer.full or buffer.pos < step:
        raise RuntimeError(
            f"{partial_buffer} holds {buffer.pos} steps, fewer than its model's {step}: "
            f"delete the {policy_path.stem}.partial* files to train this policy afresh"
        )
    buffer.pos = step
    buffer.dones[step - 1], buffer.timeouts[step - 1] = 1.0, 1.0
    record = json.loads(partial_record.read_text())
    record["evaluations"] = [tuple(e) for e in record["evaluations"] if e[0] <= step]
    return model, record


def save_partial(model: SAC, policy_path: Path, record: Any) -> None:
    """The record, the replay buffer and then the model, the step a resumed run starts at."""
    partial_model, partial_buffer, partial_record = partial_paths(policy_path)
    write_record(partial_record, record, indent=None)
    atomic_write(partial_buffer, model.save_replay_buffer, ".pkl")
    atomic_write(partial_model, model.save, ".zip")  # SB3 appends a missing suffix


def remove_partial(policy_path: Path) -> None:
    for path in partial_paths(policy_path):
        path.unlink(missing_ok=True)


def write_record(path: Path, record: Any, indent: int | None = 2) -> None:
    """A policy's record dataclass as JSON, written atomically (a kill leaves the old one)."""
    text = json.dumps(asdict(record), indent=indent)
    atomic_write(path, lambda tmp: tmp.write_text(text))


def learn_resumably(
    model: SAC,
    total_steps: int,
    checkpoint_every: int,
    checkpoint: Callable[[int, tqdm], None],
    on_step: Callable[[int, tqdm], bool] | None = None,
    desc: str = "SAC",
    progress: bool = True,
) -> None:
    """`model.learn` from the step it stopped at (a resumed run) to `total_steps`.

    `checkpoint(step, bar)` runs every `checkpoint_every` steps before the end, where the
    step's transition is already in the replay buffer; it saves the partial run (see
    `save_partial`). `on_step(step, bar)` runs after every step; False stops training.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    start = model.num_timesteps
    bar = tqdm(total=total_steps, initial=start, desc=desc, disable=not progress)

    class Hooks(BaseCallback):
        def _on_step(self) -> bool:
            bar.update(1)
            return True if on_step is None else on_step(self.num_timesteps, bar)

        def _on_rollout_end(self) -> None:
            # Here (not in _on_step) the step's transition is already in the buffer.
            step = self.num_timesteps
            if step % checkpoint_every == 0 and step < total_steps:
                checkpoint(step, bar)

    if start < total_steps:
        model.learn(
            total_timesteps=total_steps - start, callback=Hooks(), reset_num_timesteps=start == 0
        )
    bar.close()
