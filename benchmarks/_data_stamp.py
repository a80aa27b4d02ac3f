"""Which data file a cached run or baseline was trained on, so a record never mixes files.

A generated file can be made again with other contents (locomotion's SAC runs are not
repeatable across machines), while the runs cached under --root stay. Each training the
sweep starts writes the file's fingerprint beside what it trains (`data_file.json`); a
cached one stamped with another file's fingerprint is refused, and a record carries the
fingerprint only when every seed's training is stamped with the current file's.
"""

from __future__ import annotations

import json
from pathlib import Path

from stp.atomic import atomic_write
from stp.data.d4rl import d4rl_fingerprint

STAMP_FILE = "data_file.json"


class StaleDataError(RuntimeError):
    """A cached training was made from another data file than the one on disk now."""


def stamp_data_file(out: Path, data_file: Path) -> str:
    """Record in `out` that what is trained there learns from `data_file`; its fingerprint."""
    fingerprint = d4rl_fingerprint(data_file)
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"path": str(data_file), "fingerprint": fingerprint}, indent=2) + "\n"
    atomic_write(out / STAMP_FILE, lambda tmp: tmp.write_text(text))
    return fingerprint


def stamped_fingerprint(out: Path) -> str | None:
    """The fingerprint `out` was stamped with; None when it carries no stamp."""
    stamp = out / STAMP_FILE
    return json.loads(stamp.read_text())["fingerprint"] if stamp.is_file() else None


def check_data_file(out: Path, data_file: Path) -> str | None:
    """Refuse the training cached in `out` if it was stamped with another file than
    `data_file`; returns its fingerprint (None for an unstamped one, whose file is unknown)."""
    found = stamped_fingerprint(out)
    if found is None:
        return None
    current = d4rl_fingerprint(data_file)
    if found != current:
        raise StaleDataError(
            f"{out} was trained on another {data_file.name} (data fingerprint {found}, the "
            f"file now is {current}); delete the folder to retrain it on this file, or pass "
            "another --root"
        )
    return found
