"""Where datasets live: one data directory, overridable by `$STP_DATA_DIR` or a flag."""

from __future__ import annotations

import os
from pathlib import Path

from stp.data.episodes import DatasetError
from stp.tasks import TaskSpec


def resolve_data_dir(override: Path | str | None = None) -> Path:
    """`override`, else `$STP_DATA_DIR`, else `$XDG_CACHE_HOME/stp` (default ~/.cache/stp)."""
    if override is not None:
        folder, origin = Path(override).expanduser(), "--data-dir"
    elif env := os.environ.get("STP_DATA_DIR"):
        folder, origin = Path(env).expanduser(), "$STP_DATA_DIR"
    else:
        cache = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        folder, origin = Path(cache).expanduser() / "stp", "the default data directory"
    if folder.exists() and not folder.is_dir():
        raise DatasetError(f"{folder} ({origin}) is a file, not a directory; pass a directory")
    return folder


def generated_dataset_path(
    task_name: str, num_transitions: int | None, seed: int, data_dir: Path | str | None = None
) -> Path:
    """File name of a generated dataset; size and seed are in it so they never collide.

    `num_transitions` is None for data whose size is not chosen (a medium-replay buffer).
    """
    size = f"-n{num_transitions}" if num_transitions is not None else ""
    return resolve_data_dir(data_dir) / f"{task_name}{size}-seed{seed}.hdf5"


def d4rl_dataset_path(d4rl_name: str, url: str | None = None) -> Path:
    """Where D4RL caches a download: `$D4RL_DATASET_DIR` or ~/.d4rl/datasets.

    D4RL names the file after its URL's last part (which differs from the dataset name
    for kitchen and locomotion, e.g. hopper_medium-v2.hdf5), else `<d4rl_name>.hdf5`.
    """
    root = os.environ.get("D4RL_DATASET_DIR") or Path.home() / ".d4rl" / "datasets"
    name = url.rsplit("/", 1)[-1] if url else f"{d4rl_name}.hdf5"
    return Path(root).expanduser() / name


def read_instead(task: TaskSpec) -> str:
    """How to train `task` on D4RL's or Minari's data instead of generated data."""
    advice = (
        f"train on D4RL's file with --data.source d4rl "
        f"({d4rl_dataset_path(task.d4rl_name, task.d4rl_url)}) or --data.path FILE"
    )
    if task.minari_id is not None:
        advice += f", or on Minari's with --data.source minari ({task.minari_id})"
    return advice
