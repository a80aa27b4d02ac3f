"""Helper of the error tests: run `stp` in-process and return its one error line."""

from __future__ import annotations

import pytest

from stp.cli import main


def one_line_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """The command must exit 2 with one `stp: error:` line last (after any progress bar)."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    last = err.replace("\r", "\n").splitlines()[-1]
    assert last.startswith("stp: error: "), err
    return last
