"""benchmarks/maze2d_arrivals.py: the start cells it reads are the evaluation's, and its
per-cell table adds up."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from stp.envs.layouts import task_layout
from stp.envs.rollout import rollout
from stp.tasks import get_task

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import maze2d_arrivals


@dataclass
class StandStill:
    """Zero actions: the rollout's own record of each episode's first state is all we read."""

    space: gym.spaces.Box

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> StandStill:
        self.actions = np.zeros((len(observations), *self.space.shape))
        return self


@pytest.mark.parametrize("name", ["maze2d-umaze", "maze2d-medium"])
def test_start_cells_are_the_cells_the_evaluation_starts_in(name: str):
    task = get_task(name)
    played = rollout(
        task.make_env, 1, lambda _, space: StandStill(space), 6, seed=3, progress=False
    )
    layout = task_layout(task)
    starts = [tuple(int(v) for v in layout.xy_to_cell(o[:2])) for o in played.paths[:, 0]]
    assert maze2d_arrivals.start_cells(task, 6, seed=3) == starts


def test_per_start_cell_means_and_shares():
    cells = [(1, 1), (2, 1), (1, 1), (3, 3)]
    lost = np.array([[10.0, 30.0, 20.0, 0.0], [30.0, 10.0, 0.0, 0.0]])  # 2 seeds x 4 episodes
    expert = np.array([5.0, 5.0, 15.0, 0.0])
    rows = maze2d_arrivals.per_start_cell(cells, lost, expert, goal=(3, 3))
    by_cell = {row["start cell"]: row for row in rows}
    first = by_cell["(1, 1)"]
    assert first["episodes"] == 2
    assert first["STP steps off goal"] == pytest.approx(15.0)  # (10 + 20 + 30 + 0) / 4
    assert first["expert steps off goal"] == pytest.approx(10.0)
    assert first["STP - expert"] == pytest.approx(5.0)
    assert first["share of STP's lost steps"] == pytest.approx(60 / 100)
    assert by_cell["(3, 3)"]["goal cell"] and not first["goal cell"]
    assert sum(row["share of STP's lost steps"] for row in rows) == pytest.approx(1.0)
