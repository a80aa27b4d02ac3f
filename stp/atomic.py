"""Atomic file writes: a killed process never leaves a half-written file in place.

The temporary file sits beside its target as `.NAME.PID.tmp[SUFFIX]`. A failed write
removes its own; one left by a killed process (its PID no longer running) is removed
the next time the same target is written, so nothing piles up and nothing half-written
is ever read.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by another user
        return True
    return True


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Delete the temporary files of `path` left by processes that are gone."""
    return _remove_stale(path.parent, re.escape(path.name))


def remove_stale_temporaries_in(directory: Path) -> list[Path]:
    """Delete every temporary file in `directory` left by a process that is gone: a run
    killed while writing a checkpoint it will not write again (its resume starts later)."""
    return _remove_stale(Path(directory), r".+")


def _remove_stale(directory: Path, name: str) -> list[Path]:
    pattern = re.compile(rf"^\.{name}\.(\d+)\.tmp.*$")
    removed: list[Path] = []
    if not directory.is_dir():
        return removed
    for candidate in directory.iterdir():
        match = pattern.match(candidate.name)
        if match and int(match.group(1)) != os.getpid() and not _pid_alive(int(match.group(1))):
            candidate.unlink(missing_ok=True)
            removed.append(candidate)
    return removed


def atomic_write(path: Path | str, write: Callable[[Path], object], suffix: str = "") -> Path:
    """`write(tmp)` to a temporary file beside `path`, fsync it, then rename it over `path`.

    `suffix` ends the temporary name, for writers that insist on an extension (SB3's
    `.zip`); a failed write leaves `path` as it was and removes the temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{suffix}")
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as error:  # named by its target: the temporary name means nothing to a user
        if error.filename is None or Path(error.filename) not in (tmp, path):
            raise
        raise OSError(error.errno, error.strerror, str(path)) from error
    finally:
        tmp.unlink(missing_ok=True)
    return path
