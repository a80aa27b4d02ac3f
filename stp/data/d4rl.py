"""D4RL's HDF5 layout: read any D4RL file into `Episodes`, and write our own in it.

D4RL files hold flat per-step arrays: observations, actions, rewards, terminals,
timeouts, and optionally infos/* (goal, qpos, qvel). Episodes end where `terminals` or
`timeouts` is set. In maze2d files `timeouts` marks the collecting controller's arrivals
at its (random) goal cells rather than time limits, so there the episodes are the
controller's paths between arrivals, which is how maze planners cut them.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import h5py
import numpy as np

from stp.atomic import atomic_write
from stp.data.episodes import DatasetError, Episodes
from stp.storage import check_writable

REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals")
# What h5py raises on a torn or corrupt file, by where the damage is.
UNREADABLE_HDF5 = (OSError, RuntimeError, KeyError, ValueError)


def unreadable(path: Path | str, error: Exception) -> DatasetError:
    reason = (str(error).splitlines() or [type(error).__name__])[0]
    return DatasetError(f"{path}: not a readable HDF5 file ({reason})")


def write_d4rl(path: Path | str, arrays: dict[str, np.ndarray], attrs: dict | None = None) -> Path:
    """Write `arrays` (keys like "observations" or "infos/qpos") atomically to `path`.

    The file is built in memory, its size checked against the free space, then written
    beside its destination and renamed into place: a killed run or a full disk never
    leaves a partial file that would later load as data (h5py itself can crash when the
    disk fills under it).
    """
    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as f:
        for key, value in arrays.items():
            f.create_dataset(key, data=value, compression="gzip", compression_opts=1)
        for key, value in (attrs or {}).items():
            f.attrs[key] = value
    data = buffer.getbuffer()
    path = Path(path)
    check_writable(path.parent, len(data), "the dataset")
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def read_d4rl_arrays(path: Path | str) -> tuple[dict[str, np.ndarray], dict]:
    """Every dataset in the file as a flat dict ("infos/qpos" style keys), plus attrs."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(
            f"{path}: no such dataset file; generate it with `stp data generate TASK` "
            "or pass the path of a D4RL .hdf5 file you have"
        )
    arrays: dict[str, np.ndarray] = {}
    try:
        with h5py.File(path, "r") as f:

            def visit(name: str, node: object) -> None:
                if isinstance(node, h5py.Dataset):
                    arrays[name] = node[()]

            f.visititems(visit)
            attrs = dict(f.attrs)
    except UNREADABLE_HDF5 as error:
        raise unreadable(path, error) from None
    return arrays, attrs


def d4rl_fingerprint(path: Path | str) -> str:
    """A short hash of a D4RL-layout file's per-step arrays (D4RL's five keys), to tell
    which data a result came from: the file's bytes differ between two generations of the
    same data, since HDF5 keeps creation times."""
    digest = hashlib.blake2b(digest_size=8)
    try:
        with h5py.File(path, "r") as f:
            for key in (*REQUIRED_KEYS, "timeouts"):
                if key in f:
                    value = np.ascontiguousarray(f[key][()])
                    digest.update(f"{key}:{value.dtype.str}:{value.shape}".encode())
                    digest.update(value.tobytes())
    except UNREADABLE_HDF5 as error:
        raise unreadable(path, error) from None
    return digest.hexdigest()


def check_array(path: Path | str, key: str, value: np.ndarray, per_step: bool) -> None:
    """Refuse an array the loaders cannot use, naming the file and the key: values that
    are not real numbers (strings, compound or complex types) or the wrong shape
    (`per_step`: one value per step, (n,) or (n, 1); else (n, dim))."""
    value = np.asarray(value)
    if value.dtype.fields is not None or value.dtype.kind not in "biuf":
        raise DatasetError(
            f"{path}: '{key}' holds {value.dtype} values; it must hold real numbers "
            "(float, int or bool)"
        )
    if per_step:
        shape_ok = value.ndim == 1 or (value.ndim == 2 and value.shape[1] == 1)
    else:
        shape_ok = value.ndim == 2 and value.shape[1] >= 1
    if not shape_ok:
        wanted = "(steps,)" if per_step else "(steps, dim)"
        raise DatasetError(f"{path}: '{key}' has shape {value.shape}; it must be {wanted}")


def read_d4rl_attrs(path: Path | str) -> dict:
    """The file's attributes (our generated files record task, seed and generator)."""
    try:
        with h5py.File(path, "r") as f:
            return dict(f.attrs)
    except UNREADABLE_HDF5 as error:
        raise unreadable(path, error) from None


def load_d4rl(path: Path | str) -> Episodes:
    """A D4RL-layout HDF5 file as `Episodes`; refuses missing keys and bad shapes."""
    arrays, _ = read_d4rl_arrays(path)
    missing = [key for key in REQUIRED_KEYS if key not in arrays]
    if missing:
        raise DatasetError(
            f"{path}: missing key(s) {', '.join(missing)}; a D4RL file needs "
            f"{', '.join(REQUIRED_KEYS)} (and usually timeouts)"
        )
    for key in ("observations", "actions"):
        check_array(path, key, arrays[key], per_step=False)
    for key in ("rewards", "terminals", "timeouts"):
        if key in arrays:
            check_array(path, key, arrays[key], per_step=True)
    n = len(arrays["observations"])
    timeouts = arrays.get("timeouts", np.zeros(n, dtype=bool))
    for key in (*REQUIRED_KEYS[1:], "timeouts"):
        length = len(timeouts) if key == "timeouts" else len(arrays[key])
        if length != n:
            raise DatasetError(
                f"{path}: '{key}' has {length} rows but 'observations' has {n}; "
                "the file is truncated or mixes datasets"
            )
    terminals = np.asarray(arrays["terminals"], dtype=bool).reshape(-1)
    ends = terminals | np.asarray(timeouts, dtype=bool).reshape(-1)
    return Episodes.from_flat(
        observations=arrays["observations"],
        actions=arrays["actions"],
        rewards=arrays["rewards"],
        terminals=terminals,
        episode_ends=ends,
        source=str(path),
    )
