"""One writer per run directory: a lock held for the whole life of a training run.

`filelock` takes an OS-level lock (flock) on `run.lock`; the OS releases it when its
process dies, so a lock left by a killed run is taken over by the next one without any
clean-up. The holder's PID is written beside it (`run.lock.pid`, not into the lock file,
which every contender opens), so a refused second writer can say who holds the run.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from filelock import FileLock, Timeout


class RunDirectoryError(ValueError):
    """The run directory is a file, or another process is writing it."""


@contextmanager
def run_lock(root: Path) -> Iterator[None]:
    """Hold `root`'s lock for the body; refuse at once if another process holds it."""
    if root.exists() and not root.is_dir():
        raise RunDirectoryError(
            f"--run-dir {root} is a file, not a directory; pass a directory (new or a run's)"
        )
    root.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(root / "run.lock"))
    owner = root / "run.lock.pid"
    try:
        lock.acquire(timeout=0)
    except Timeout:
        holder = owner.read_text().strip() if owner.is_file() else "unknown"
        raise RunDirectoryError(
            f"{root} is being written by another stp process (PID {holder}); wait for it "
            "to finish or stop it, or pass another --run-dir"
        ) from None
    owner.write_text(f"{os.getpid()}\n")
    try:
        yield
    finally:
        owner.unlink(missing_ok=True)
        lock.release()
