"""Can a folder take what a command will write? Asked before the work, not after it.

A full disk, a read-only mount, missing permissions or a file standing where a folder
should be are the user's to fix, so each is one `StorageError` naming the folder and
the fix; `describe_os_error` words the same faults when they surface at a write.
"""

from __future__ import annotations

import errno
import shutil
import tempfile
from pathlib import Path


class StorageError(ValueError):
    """A folder cannot take the files a command writes (full, read-only, not a folder)."""


FIXES = {
    errno.ENOSPC: "free disk space or choose a folder on another disk",
    errno.EDQUOT: "free space within your disk quota or choose another folder",
    errno.EROFS: "the file system is read-only: choose a writable folder",
    errno.EACCES: "fix its permissions or choose a folder you can write",
    errno.EPERM: "fix its permissions or choose a folder you can write",
    errno.ENOTDIR: "a file stands where a folder should be: move it or choose another path",
    errno.EISDIR: "a folder stands where a file should be: move it or choose another path",
}


def describe_os_error(error: OSError) -> str | None:
    """One line for an OSError that is a storage fault of the user's, else None (a bug)."""
    fix = FIXES.get(error.errno or -1)
    if fix is None:
        return None
    where = error.filename if error.filename is not None else "a file"
    return f"{where}: {error.strerror}; {fix}"


def _existing_ancestor(folder: Path) -> Path:
    for candidate in (folder, *folder.parents):
        if candidate.exists():
            return candidate
    return Path("/")


def check_writable(folder: Path, needed_bytes: int = 0, what: str = "files") -> None:
    """Refuse `folder` unless it can be created, written, and has `needed_bytes` free.

    Creates the folder (as the command would) and a temporary file in it, removed at once.
    """
    folder = Path(folder)
    ancestor = _existing_ancestor(folder)
    if not ancestor.is_dir():
        raise StorageError(
            f"{folder}: cannot write {what} there, {ancestor} is a file; {FIXES[errno.ENOTDIR]}"
        )
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-check-"):
            pass
    except OSError as error:
        fix = FIXES.get(error.errno or -1, "choose another folder")
        raise StorageError(
            f"{folder}: cannot write {what} there ({error.strerror}); {fix}"
        ) from None
    free = shutil.disk_usage(folder).free
    if free < needed_bytes:
        raise StorageError(
            f"{folder}: {what} need about {_size(needed_bytes)} but only {_size(free)} is "
            f"free; {FIXES[errno.ENOSPC]}"
        )


def _size(n: float) -> str:
    return f"{n / 2**20:.1f} MB" if n < 2**30 else f"{n / 2**30:.1f} GB"
