"""D4RL-layout HDF5: roundtrip, atomic writes, and one-line refusals of bad files."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from stp.data.d4rl import d4rl_fingerprint, load_d4rl, read_d4rl_arrays, write_d4rl
from stp.data.episodes import DatasetError


def _arrays(n: int = 12, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    terminals = np.zeros(n, bool)
    timeouts = np.zeros(n, bool)
    terminals[2] = True  # episode 0: steps 0..2 (terminal)
    timeouts[6] = True  # episode 1: steps 3..6 (timeout)
    timeouts[7] = True  # episode 2: step 7 alone
    # episode 3: steps 8..11, no flag at all (trailing, must be kept)
    return {
        "observations": rng.normal(size=(n, 3)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, 2)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": terminals,
        "timeouts": timeouts,
        "infos/goal": rng.normal(size=(n, 2)).astype(np.float32),
    }


def test_roundtrip_splits_at_terminals_or_timeouts(tmp_path: Path) -> None:
    arrays = _arrays()
    path = write_d4rl(tmp_path / "sub" / "data.hdf5", arrays, attrs={"task": "x", "seed": 3})
    assert path == tmp_path / "sub" / "data.hdf5" and path.is_file()

    raw, attrs = read_d4rl_arrays(path)
    assert set(raw) == set(arrays)
    for key, value in arrays.items():
        np.testing.assert_array_equal(raw[key], value)
    assert attrs["task"] == "x" and attrs["seed"] == 3

    episodes = load_d4rl(path)
    assert episodes.source == str(path)
    np.testing.assert_array_equal(episodes.starts, [0, 3, 7, 8])
    np.testing.assert_array_equal(episodes.lengths, [3, 4, 1, 4])
    np.testing.assert_array_equal(episodes.observations, arrays["observations"])
    np.testing.assert_array_equal(episodes.actions, arrays["actions"])
    np.testing.assert_array_equal(episodes.rewards, arrays["rewards"])
    np.testing.assert_array_equal(episodes.terminals, arrays["terminals"])
    assert episodes.observations.dtype == np.float32
    assert episodes.terminals.dtype == bool
    np.testing.assert_array_equal(episodes.starts, [0, 3, 7, 8])
    np.testing.assert_array_equal(episodes.lengths, [3, 4, 1, 4])


def test_episodes_written_back_in_d4rl_layout_keep_every_boundary(tmp_path: Path) -> None:
    episodes = load_d4rl(write_d4rl(tmp_path / "d.hdf5", _arrays()))
    arrays = episodes.to_d4rl_arrays()
    # The trailing unflagged episode gets its timeout; the terminal step gets none.
    np.testing.assert_array_equal(np.flatnonzero(arrays["timeouts"]), [6, 7, 11])
    np.testing.assert_array_equal(np.flatnonzero(arrays["terminals"]), [2])
    again = load_d4rl(write_d4rl(tmp_path / "again.hdf5", arrays))
    for key in ("observations", "actions", "rewards", "terminals", "starts", "lengths"):
        np.testing.assert_array_equal(getattr(again, key), getattr(episodes, key))


def test_roundtrip_without_timeouts_key(tmp_path: Path) -> None:
    arrays = _arrays()
    del arrays["timeouts"]
    episodes = load_d4rl(write_d4rl(tmp_path / "d.hdf5", arrays))
    np.testing.assert_array_equal(episodes.starts, [0, 3])
    np.testing.assert_array_equal(episodes.lengths, [3, 9])


def test_rewrite_replaces_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "d.hdf5"
    write_d4rl(path, _arrays(seed=0))
    write_d4rl(path, _arrays(n=10, seed=1))
    episodes = load_d4rl(path)
    assert episodes.num_transitions == 10
    np.testing.assert_array_equal(episodes.observations, _arrays(n=10, seed=1)["observations"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.hdf5"]


def _fail_on_second_key(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    original = h5py.Group.create_dataset
    written: list[str] = []

    def create_dataset(self, name, *args, **kwargs):
        if written:
            raise OSError(f"disk full while writing {name}")
        written.append(name)
        return original(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.File, "create_dataset", create_dataset)
    return written


def test_failed_write_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    written = _fail_on_second_key(monkeypatch)
    path = tmp_path / "out" / "d.hdf5"
    with pytest.raises(OSError, match="disk full"):
        write_d4rl(path, _arrays())
    assert written == ["observations"]  # it really failed midway
    assert not path.exists()
    # The file is built in memory first: nothing, not even a temporary file, reached disk.
    assert not path.parent.exists() or list(path.parent.iterdir()) == []


def test_failed_write_keeps_existing_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "d.hdf5"
    write_d4rl(path, _arrays(seed=0))
    before = path.read_bytes()
    mtime = path.stat().st_mtime_ns
    _fail_on_second_key(monkeypatch)
    with pytest.raises(OSError, match="disk full"):
        write_d4rl(path, _arrays(n=20, seed=5))
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert path.stat().st_mtime_ns == mtime
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.hdf5"]
    np.testing.assert_array_equal(load_d4rl(path).observations, _arrays(seed=0)["observations"])


def _write_raw(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write without any of write_d4rl's care, as a foreign tool might."""
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            f.create_dataset(key, data=value)


def _drop(key: str):
    def edit(arrays: dict[str, np.ndarray]) -> None:
        del arrays[key]

    return edit


def _shorten(key: str):
    def edit(arrays: dict[str, np.ndarray]) -> None:
        arrays[key] = arrays[key][:-2]

    return edit


def _nan_observations(arrays: dict[str, np.ndarray]) -> None:
    arrays["observations"][4, 1] = np.nan


def _inf_rewards(arrays: dict[str, np.ndarray]) -> None:
    arrays["rewards"][5] = np.inf


def _flat_observations(arrays: dict[str, np.ndarray]) -> None:
    arrays["observations"] = arrays["observations"][:, 0].copy()


BAD_FILES = {
    "missing key": (_drop("rewards"), "rewards"),
    "short actions": (_shorten("actions"), "'actions'"),
    "short timeouts": (_shorten("timeouts"), "'timeouts'"),
    "nan observations": (_nan_observations, "'observations'"),
    "inf rewards": (_inf_rewards, "'rewards'"),
    "1-D observations": (_flat_observations, "'observations'"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_file_refused_in_one_line(tmp_path: Path, case: str) -> None:
    edit, key = BAD_FILES[case]
    arrays = _arrays()
    edit(arrays)
    path = tmp_path / f"{case.replace(' ', '_')}.hdf5"
    _write_raw(path, arrays)
    before = path.read_bytes()
    mtime = path.stat().st_mtime_ns
    with pytest.raises(DatasetError) as info:
        load_d4rl(path)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    assert key in message
    assert path.read_bytes() == before
    assert path.stat().st_mtime_ns == mtime


def test_nan_message_names_the_first_bad_row(tmp_path: Path) -> None:
    arrays = _arrays()
    _nan_observations(arrays)
    path = tmp_path / "nan.hdf5"
    _write_raw(path, arrays)
    with pytest.raises(DatasetError, match="first at row 4"):
        load_d4rl(path)


def test_missing_file_refused_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / "nowhere" / "d.hdf5"
    with pytest.raises(DatasetError) as info:
        load_d4rl(path)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    assert "stp data generate" in message
    assert not path.parent.exists()  # looking did not create anything


def test_not_hdf5_refused(tmp_path: Path) -> None:
    path = tmp_path / "junk.hdf5"
    path.write_bytes(b"this is not an hdf5 file\n")
    before = path.read_bytes()
    with pytest.raises(DatasetError) as info:
        load_d4rl(path)
    assert str(path) in str(info.value)
    assert path.read_bytes() == before


def test_fingerprint_names_the_data_not_the_file_bytes(tmp_path: Path) -> None:
    first = write_d4rl(tmp_path / "a.hdf5", _arrays(), {"generator": "x"})
    again = write_d4rl(tmp_path / "b.hdf5", _arrays(), {"generator": "y"})
    assert d4rl_fingerprint(first) == d4rl_fingerprint(again)
    changed = _arrays()
    changed["actions"][5, 1] += 1e-3
    assert d4rl_fingerprint(write_d4rl(tmp_path / "c.hdf5", changed)) != d4rl_fingerprint(first)
    flags = _arrays()
    flags["timeouts"][9] = True  # another episode boundary, same steps
    assert d4rl_fingerprint(write_d4rl(tmp_path / "d.hdf5", flags)) != d4rl_fingerprint(first)
    (tmp_path / "e.hdf5").write_bytes(b"not hdf5")
    with pytest.raises(DatasetError, match=r"e\.hdf5: not a readable HDF5 file"):
        d4rl_fingerprint(tmp_path / "e.hdf5")
