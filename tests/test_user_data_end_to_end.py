"""`stp train` then `stp evaluate` on Kitchen and Adroit data in the layouts users have:
D4RL files (by D4RL's cache name or by path) and Minari datasets (by the task's id or
--data.minari-id), with the paper's H and M; one short evaluation episode each."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stp.cli import main
from stp.runs.run_dir import read_config
from stp.tasks import get_task

# (task, how the data are named): every task is read from both layouts.
CASES = [
    ("kitchen-mixed", "d4rl"),
    ("kitchen-mixed", "minari-id"),
    ("kitchen-partial", "path"),
    ("kitchen-partial", "minari"),
    ("pen-expert", "d4rl"),
    ("pen-expert", "minari"),
    ("door-expert", "path"),
    ("door-expert", "minari-id"),
]


def data_options(user_data, name: str, how: str) -> list[str]:
    task = get_task(name)
    return {
        "d4rl": ["--data.source", "d4rl"],
        "path": ["--data.path", str(user_data.d4rl_file(name))],
        "minari": ["--data.source", "minari"],
        "minari-id": ["--data.minari-id", str(task.minari_id)],
    }[how]


@pytest.mark.parametrize(("name", "how"), CASES)
def test_train_then_evaluate(user_data, monkeypatch, tmp_path, capsys, name, how):
    monkeypatch.setenv("D4RL_DATASET_DIR", str(user_data.d4rl_dir))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(user_data.minari_root))
    task, run_dir = get_task(name), tmp_path / "run"
    main(["train", name, "--steps", "2", "--batch-size", "4", "--run-dir", str(run_dir),
          *data_options(user_data, name, how)])  # fmt: skip
    saved = read_config(run_dir)
    assert (saved.horizon, saved.stride) == (task.horizon, task.stride)  # the paper's
    main(["evaluate", str(run_dir), "--episodes", "1", "--candidates", "2",
          "--sampling-steps", "1", "--no-warm-start", "--no-feasibility", "--no-plot"])  # fmt: skip
    out = capsys.readouterr().out
    assert f"| {name} | 1 |" in out
    result = json.loads((run_dir / "eval" / "K1-C2-nowarm-nofea-step2-n1-seed0.json").read_text())
    (episode_return,) = result["returns"]
    assert result["score_mean"] == pytest.approx(task.normalize_score(episode_return))
    if task.domain == "kitchen":
        # Return = targets completed (D4RL's protocol), so the score is 25 x that.
        assert episode_return in (0.0, 1.0, 2.0, 3.0, 4.0)
        assert result["score_mean"] == pytest.approx(25 * episode_return)
        assert result["success_rate"] is None
    else:
        assert result["success_rate"] in (0.0, 1.0)  # from the env's info["success"]
        assert np.isfinite(episode_return)
