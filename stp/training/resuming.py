"""Starting or resuming a run in its directory: the saved config, which checkpoint to
resume from, and whether a directory holds this very run."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from stp.atomic import atomic_write
from stp.runs.checkpoint import CheckpointError, load_checkpoint
from stp.runs.config import RunConfig, config_to_dict
from stp.runs.run_dir import BOOKKEEPING, RunPaths, changed_keys, read_config


def write_config(paths: RunPaths, config: RunConfig) -> None:
    text = json.dumps(config_to_dict(config), indent=2) + "\n"
    atomic_write(paths.config, lambda tmp: tmp.write_text(text))


def resume_checkpoint(paths: RunPaths) -> tuple[Path, dict] | None:
    """(file, payload) a resume starts from: last.pt, or where it is missing or unreadable
    (a full disk, a deleted file) the newest readable step_*.pt; None if the run has no
    checkpoint file at all. Unreadable files only: one error naming them."""
    unreadable = []
    for path in paths.checkpoints():
        try:
            return path, load_checkpoint(path)
        except CheckpointError:
            unreadable.append(path.name)
    if unreadable:
        raise CheckpointError(
            f"{paths.root}: no readable checkpoint to resume from ({', '.join(unreadable)} "
            "unreadable); delete the run directory to start over"
        )
    return None


def resumes(config: RunConfig) -> bool:
    """Whether `config`'s run directory holds this very run (resume) or nothing (start).

    A directory holding a run with other settings is refused: its checkpoints would mix
    two runs. Used by `stp run` and the benchmarks, which rerun the same command.
    """
    paths = RunPaths(config.run_dir)
    if not paths.checkpoints():
        return False
    saved = config_to_dict(read_config(paths.root))
    wanted = config_to_dict(config)
    changed = changed_keys(saved, wanted, ignored=BOOKKEEPING)
    if changed:
        raise FileExistsError(
            f"{paths.root} holds a run with other settings ({', '.join(changed)}); "
            "pass another --run-dir, or delete it to start over"
        )
    return True


def resume_config(run_dir: Path, steps: int | None = None) -> RunConfig:
    """The saved config of the run in `run_dir`, its end moved to `steps` if given."""
    config = dataclasses.replace(read_config(run_dir), run_dir=Path(run_dir))
    return config if steps is None else dataclasses.replace(config, steps=steps)
