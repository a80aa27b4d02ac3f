"""Minari datasets read straight from their HDF5 files into `Episodes`.

Minari (0.5) keeps a dataset with id `namespace/name-vN` in
`<root>/namespace/name-vN/data/`, as `main_data.hdf5` and `metadata.json`; the root is
`$MINARI_DATASETS_PATH` or `~/.minari/datasets`. The HDF5 file holds one group per
episode, `episode_<i>`, with `observations` (T+1 rows: the final observation is kept),
`actions`, `rewards`, `terminations` and `truncations` (T rows each). Dict
observations are groups of datasets, tuple ones groups named `_index_<k>`.

Only h5py is needed here: the `minari` package is an optional extra, used to download
or create datasets, never to read them.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import h5py
import numpy as np

from stp.data.episodes import DatasetError, Episodes
from stp.envs.recorded import AGENT_STATE_KEY, natural_key

MAIN_FILE = "main_data.hdf5"
METADATA_FILE = "metadata.json"
EPISODE_KEYS = ("observations", "actions", "rewards", "terminations", "truncations")
ACHIEVED_KEY = "achieved_goal"

_EPISODE_NAME = re.compile(r"episode_(\d+)")


def minari_root() -> Path:
    """Where Minari keeps datasets: `$MINARI_DATASETS_PATH`, else `~/.minari/datasets`."""
    env = os.environ.get("MINARI_DATASETS_PATH")
    if env:
        return Path(env).expanduser()
    return Path.home() / ".minari" / "datasets"


def minari_dataset_dir(dataset_id: str, root: Path | str | None = None) -> Path:
    """The folder of `dataset_id` (e.g. `D4RL/pointmaze/umaze-v2`) under `root`.

    The folder holds `data/main_data.hdf5` and `data/metadata.json`.
    """
    parts = dataset_id.strip().strip("/").split("/")
    if not dataset_id.strip() or any(part in ("", ".", "..") for part in parts):
        raise DatasetError(
            f"'{dataset_id}' is not a Minari dataset id; use the form "
            "namespace/name-vN, e.g. D4RL/pointmaze/umaze-v2"
        )
    base = Path(root).expanduser() if root is not None else minari_root()
    return base.joinpath(*parts)


def _data_dir(dataset_id: str, root: Path | str | None) -> Path:
    """The dataset's `data/` folder, refusing a dataset that is not there."""
    folder = minari_dataset_dir(dataset_id, root)
    if not folder.is_dir():
        base = Path(root).expanduser() if root is not None else minari_root()
        if root is not None:
            origin = "the root passed in"
        elif os.environ.get("MINARI_DATASETS_PATH"):
            origin = "from $MINARI_DATASETS_PATH"
        else:
            origin = "the default; set MINARI_DATASETS_PATH to use another"
        raise DatasetError(
            f"Minari dataset '{dataset_id}' not found: looked in {folder} (root {base}, "
            f"{origin}); on a connected machine fetch it with `pip install 'minari[hdf5]' && "
            f"minari download {dataset_id}`, copy its folder (with data/{MAIN_FILE}) there, "
            "or point MINARI_DATASETS_PATH at the root that holds it"
        )
    return folder / "data"


def load_minari_metadata(dataset_id: str, root: Path | str | None = None) -> dict:
    """The dataset's `metadata.json` as Minari wrote it.

    Keys include total_episodes, total_steps, dataset_id, env_spec and, when the
    creator gave them, ref_min_score / ref_max_score (for normalized scores). Spaces
    and env specs are JSON strings inside the JSON, as Minari stores them.
    """
    path = _data_dir(dataset_id, root) / METADATA_FILE
    if not path.is_file():
        raise DatasetError(
            f"{path}: no such file; a Minari dataset keeps its metadata there, so copy "
            "the whole dataset folder again"
        )
    try:
        metadata = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DatasetError(
            f"{path}: not readable JSON ({error}); copy the dataset folder again"
        ) from None
    if not isinstance(metadata, dict):
        raise DatasetError(f"{path}: holds no JSON object; copy the dataset folder again")
    return metadata


def _as_rows(node: h5py.Dataset | h5py.Group, name: str, where: str) -> np.ndarray:
    """A (possibly nested) dataset or group as a 2-D float array (rows, features).

    Groups are flattened by concatenating their members in sorted key order.
    """
    if isinstance(node, h5py.Group):
        keys = sorted(node.keys(), key=natural_key)
        if not keys:
            raise DatasetError(
                f"{where}: '{name}' is an empty group; re-create the dataset with Minari"
            )
        parts = [_as_rows(node[key], f"{name}/{key}", where) for key in keys]
        rows = {len(part) for part in parts}
        if len(rows) > 1:
            sizes = ", ".join(f"{key}: {len(part)}" for key, part in zip(keys, parts, strict=True))
            raise DatasetError(
                f"{where}: the members of '{name}' have different row counts ({sizes}); "
                "the file is truncated or corrupt, re-create the dataset with Minari"
            )
        return np.concatenate(parts, axis=-1)
    if not isinstance(node, h5py.Dataset):
        raise DatasetError(f"{where}: '{name}' is not an HDF5 dataset or group")
    array = node[()]
    if not (np.issubdtype(array.dtype, np.number) or array.dtype == np.bool_):
        raise DatasetError(
            f"{where}: '{name}' holds non-numeric data (dtype {array.dtype}, e.g. "
            "JPEG-encoded images or text); STP plans over numeric state vectors, so "
            "use a dataset with vector observations"
        )
    if array.ndim == 0:
        raise DatasetError(f"{where}: '{name}' is a scalar, not one row per step")
    width = int(np.prod(array.shape[1:]))  # explicit: an episode with no steps has 0 rows
    return array.reshape(len(array), width).astype(np.float32)


def _read_episode(
    group: h5py.Group, name: str, path: Path, with_position: bool = False
) -> Episodes | None:
    """One `episode_<i>` group as a single-episode `Episodes` (None if it has no steps)."""
    where = f"{path}: {name}"
    missing = [key for key in EPISODE_KEYS if key not in group]
    if missing:
        raise DatasetError(
            f"{where} has no {', '.join(repr(k) for k in missing)}; every Minari episode "
            f"needs {', '.join(EPISODE_KEYS)}, so re-create or re-copy the dataset"
        )
    obs_node = group["observations"]
    if isinstance(obs_node, h5py.Group) and AGENT_STATE_KEY in obs_node:
        # Goal-conditioned: plan over the agent's state; the goal lives in the rewards.
        observations = _as_rows(obs_node[AGENT_STATE_KEY], f"observations/{AGENT_STATE_KEY}", where)
        if with_position:  # D4RL's AntMaze layout: (x, y) = achieved_goal, then the body
            if ACHIEVED_KEY not in obs_node:
                raise DatasetError(
                    f"{where}: its observations have no '{ACHIEVED_KEY}' (the agent's x, y); "
                    "is this a gymnasium-robotics maze dataset?"
                )
            position = _as_rows(obs_node[ACHIEVED_KEY], f"observations/{ACHIEVED_KEY}", where)
            observations = np.concatenate([position, observations], axis=1)
    else:
        observations = _as_rows(obs_node, "observations", where)
    actions = _as_rows(group["actions"], "actions", where)
    steps = len(actions)
    if len(observations) != steps + 1:
        raise DatasetError(
            f"{where}: 'observations' has {len(observations)} rows but 'actions' has "
            f"{steps}; Minari stores T+1 observations for T actions (the final one "
            "included), so the file is truncated or corrupt: re-create or re-copy it"
        )
    flags = {}
    for key in EPISODE_KEYS[2:]:
        node = group[key]
        values = node[()] if isinstance(node, h5py.Dataset) else None
        if values is None or np.ndim(values) == 0 or np.size(values) != steps:
            got = "a group" if values is None else f"shape {np.shape(values)}"
            raise DatasetError(
                f"{where}: '{key}' has {got} but 'actions' has {steps} rows; every "
                "per-step array needs one value per action, so re-create or re-copy it"
            )
        flags[key] = np.asarray(values).reshape(-1)
    if steps == 0:
        return None
    return Episodes(
        observations=observations[:-1],
        actions=actions,
        rewards=flags["rewards"].astype(np.float32),
        terminals=flags["terminations"].astype(bool),
        starts=np.zeros(1, dtype=np.int64),
        lengths=np.array([steps], dtype=np.int64),
        source=where,
    )


def load_minari(
    dataset_id: str, root: Path | str | None = None, with_position: bool = False
) -> Episodes:
    """A local Minari dataset (HDF5 format) as `Episodes`, one per `episode_<i>` group.

    Episodes come in numeric order of i; step t pairs observations[t] with actions[t]
    (the final observation of each episode is dropped). Goal-conditioned dict
    observations keep only their `observation` entry (the agent state); other dict or
    tuple observations are flattened by concatenating their entries in sorted key
    order. `terminals` are Minari's `terminations`; truncations only end an episode,
    which every episode's last step does anyway. Episodes with no steps are skipped.
    `with_position` puts the `achieved_goal` (the agent's x, y) in front of the agent
    state, D4RL's AntMaze layout.
    """
    path = _data_dir(dataset_id, root) / MAIN_FILE
    if not path.is_file():
        raise DatasetError(
            f"{path}: no such file; only Minari's HDF5 format is read here (a dataset in "
            "another format, e.g. arrow, must be re-created with data_format='hdf5'), "
            "or the copy is incomplete: copy the whole dataset folder again"
        )
    parts: list[Episodes] = []
    try:
        with h5py.File(path, "r") as f:
            names = [
                (int(match.group(1)), key)
                for key in f
                if (match := _EPISODE_NAME.fullmatch(key)) is not None
            ]
            if not names:
                raise DatasetError(
                    f"{path}: holds no episode_<i> groups; it is empty or not a Minari "
                    "dataset file, so re-create or re-copy it"
                )
            for _, name in sorted(names):
                group = f[name]
                if not isinstance(group, h5py.Group):
                    raise DatasetError(
                        f"{path}: '{name}' is not a group; re-create or re-copy the dataset"
                    )
                episode = _read_episode(group, name, path, with_position)
                if episode is not None:
                    parts.append(episode)
    except OSError as error:
        raise DatasetError(
            f"{path}: not a readable HDF5 file ({error}); copy the dataset folder again"
        ) from None
    if not parts:
        raise DatasetError(f"{path}: every episode is empty; the dataset holds no steps")
    return Episodes.concatenate(parts, source=str(path))
