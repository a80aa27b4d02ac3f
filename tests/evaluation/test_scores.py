"""D4RL-normalised scores, standard errors, success rates and the Markdown table."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stp.evaluation.scores import (
    ScoreSummary,
    format_table,
    standard_error,
    sticky_returns,
    summarize,
)
from stp.tasks import get_task


def one_step(returns: np.ndarray) -> np.ndarray:
    """Per-step rewards of episodes that earn their whole return on one step."""
    return np.asarray(returns, dtype=np.float64)[:, None]


def test_summarize_normalises_each_episode() -> None:
    task = get_task("hopper-medium")
    returns = np.array([100.0, 1500.0, 3000.0])
    summary = summarize(task, one_step(returns), np.zeros(3, dtype=bool))
    lo, hi = -20.272305, 3234.3
    scores = 100.0 * (returns - lo) / (hi - lo)
    assert summary.task == "hopper-medium"
    assert summary.episodes == 3
    np.testing.assert_allclose(summary.score_mean, scores.mean())
    np.testing.assert_allclose(summary.score_sem, scores.std(ddof=1) / np.sqrt(3))
    np.testing.assert_allclose(summary.return_mean, returns.mean())
    np.testing.assert_allclose(summary.return_sem, returns.std(ddof=1) / np.sqrt(3))
    # The reference returns themselves score 0 and 100.
    at_refs = summarize(task, one_step(np.array([lo, hi])), np.zeros(2, dtype=bool))
    np.testing.assert_allclose(at_refs.score_mean, 50.0)
    np.testing.assert_allclose(at_refs.score_sem, 50.0)  # std(ddof=1) 70.7 / sqrt(2)


def test_summarize_maze_scores_against_maze_references() -> None:
    task = get_task("maze2d-umaze")
    returns = np.array([23.85, 161.86, 92.855, 300.0])
    summary = summarize(task, one_step(returns), np.ones(4, dtype=bool))
    scores = np.array([0.0, 100.0, 50.0, 100.0 * (300.0 - 23.85) / (161.86 - 23.85)])
    np.testing.assert_allclose(summary.score_mean, scores.mean())
    np.testing.assert_allclose(summary.score_sem, scores.std(ddof=1) / 2.0)


def test_standard_error_is_sample_std_over_sqrt_n() -> None:
    values = np.array([1.0, 2.0, 4.0, 9.0])
    np.testing.assert_allclose(standard_error(values), np.std(values, ddof=1) / 2.0)
    assert standard_error(np.array([5.0, 5.0, 5.0])) == 0.0
    assert standard_error(np.array([3.0])) == 0.0


def test_summarize_single_episode_has_zero_sem() -> None:
    summary = summarize(get_task("maze2d-umaze"), one_step(np.array([50.0])), np.array([True]))
    assert summary.episodes == 1
    assert summary.score_sem == 0.0
    assert summary.return_sem == 0.0
    np.testing.assert_allclose(summary.return_mean, 50.0)
    np.testing.assert_allclose(summary.score_mean, 100.0 * (50.0 - 23.85) / (161.86 - 23.85))


def test_success_rate_for_maze_is_mean_of_successes() -> None:
    successes = np.array([True, False, True, True, False])
    summary = summarize(get_task("maze2d-umaze"), one_step(np.arange(5.0)), successes)
    assert summary.success_rate == pytest.approx(0.6)
    none = summarize(get_task("maze2d-umaze"), one_step(np.zeros(2)), np.zeros(2, dtype=bool))
    assert none.success_rate == 0.0


@pytest.mark.parametrize("task", ["hopper-medium", "halfcheetah-medium-replay", "kitchen-mixed"])
def test_success_rate_is_none_where_the_env_reports_no_success(task: str) -> None:
    summary = summarize(get_task(task), one_step(np.arange(3.0)), np.ones(3, dtype=bool))
    assert summary.success_rate is None


@pytest.mark.parametrize("task", ["antmaze-medium-play", "pen-expert"])
def test_goal_tasks_report_a_success_rate(task: str) -> None:
    summary = summarize(get_task(task), one_step(np.arange(2.0)), np.array([True, False]))
    assert summary.success_rate == pytest.approx(0.5)


def _summary(success_rate: float | None) -> ScoreSummary:
    return ScoreSummary(
        task="some-task",
        episodes=7,
        score_mean=61.234,
        score_sem=2.06,
        return_mean=1234.56,
        return_sem=10.04,
        success_rate=success_rate,
    )


def test_format_table_rows_and_success_column() -> None:
    table = format_table([("stp", _summary(0.75)), ("baseline", _summary(None))])
    lines = table.split("\n")
    assert len(lines) == 4
    assert lines[0] == "| variant | task | episodes | D4RL score (plain sum) | return | success |"
    assert lines[1] == "| --- | --- | --- | --- | --- | --- |"
    assert lines[2] == "| stp | some-task | 7 | 61.2 ± 2.1 | 1234.6 ± 10.0 | 75% |"
    assert lines[3] == "| baseline | some-task | 7 | 61.2 ± 2.1 | 1234.6 ± 10.0 | n/a |"
    assert format_table([("zero", _summary(0.0))]).endswith("| 0% |")


def test_format_table_empty_is_header_only() -> None:
    assert len(format_table([]).split("\n")) == 2


def test_to_dict_round_trips() -> None:
    for rate in (0.5, None):
        summary = _summary(rate)
        as_dict = summary.to_dict()
        assert as_dict == {
            "task": "some-task",
            "episodes": 7,
            "score_mean": 61.234,
            "score_sem": 2.06,
            "return_mean": 1234.56,
            "return_sem": 10.04,
            "success_rate": rate,
            "sticky_score_mean": None,
            "sticky_score_sem": None,
            "normalized": True,
        }
        assert ScoreSummary(**as_dict) == summary


def test_sticky_protocol_counts_every_step_from_the_first_arrival() -> None:
    rewards = np.array(
        [
            [0, 0, 1, 0, 0, 1],  # arrives at step 2, leaves: D4RL 2, sticky 4
            [0, 0, 0, 0, 0, 0],  # never arrives: both 0
            [1, 1, 1, 1, 1, 1],  # starts and stays on the goal: both 6
        ],
        dtype=float,
    )
    np.testing.assert_array_equal(sticky_returns(rewards), [4, 0, 6])
    task = get_task("maze2d-umaze")
    summary = summarize(task, rewards, np.array([True, False, True]))
    np.testing.assert_allclose(
        summary.score_mean, np.mean([task.normalize_score(r) for r in (2, 0, 6)])
    )
    np.testing.assert_allclose(
        summary.sticky_score_mean, np.mean([task.normalize_score(r) for r in (4, 0, 6)])
    )
    table = format_table([("stp", summary)])
    assert "D4RL score (plain sum)" in table and "after-first-arrival score" in table
    # Other domains have no such protocol.
    hopper = summarize(get_task("hopper-medium"), rewards, np.zeros(3, dtype=bool))
    assert hopper.sticky_score_mean is None
    assert "after-first-arrival" not in format_table([("stp", hopper)])


def test_format_table_with_a_maze_a_raw_score_and_no_sticky_score() -> None:
    maze = dataclasses.replace(_summary(1.0), sticky_score_mean=80.04, sticky_score_sem=1.26)
    raw = dataclasses.replace(_summary(None), normalized=False)
    assert format_table([("maze", maze), ("raw", raw)]).split("\n") == [
        "| variant | task | episodes | D4RL score (plain sum) | after-first-arrival score |"
        " return | success |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        "| maze | some-task | 7 | 61.2 ± 2.1 | 80.0 ± 1.3 | 1234.6 ± 10.0 | 100% |",
        "| raw | some-task | 7 | 61.2 ± 2.1 (raw return: no reference returns) | n/a |"
        " 1234.6 ± 10.0 | n/a |",
    ]


def test_a_task_without_reference_returns_is_scored_by_its_return() -> None:
    task = dataclasses.replace(get_task("hopper-medium"), ref_min_score=None, ref_max_score=None)
    returns = np.array([10.0, 30.0])
    summary = summarize(task, one_step(returns), np.zeros(2, dtype=bool))
    assert summary.normalized is False and task.normalized is False
    assert summary.score_mean == summary.return_mean == 20.0
    assert summarize(get_task("hopper-medium"), one_step(returns), np.zeros(2, bool)).normalized
    for low, high in ((None, 1.0), (0.0, None)):  # one reference alone cannot normalise
        half = dataclasses.replace(task, ref_min_score=low, ref_max_score=high)
        assert not half.normalized and half.normalize_score(7.5) == 7.5
