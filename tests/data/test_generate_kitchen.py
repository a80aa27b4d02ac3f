"""Scripted kitchen data: the Cartesian controller, the seven subtask scripts, D4RL's
composition and layout, and a generated file read back as a D4RL kitchen file."""

from __future__ import annotations

import json
from collections.abc import Iterator

import mujoco
import numpy as np
import pytest
from user_formats import d4rl_kitchen_reward

from stp.data.d4rl import read_d4rl_arrays
from stp.data.generate.kitchen import (
    PARTIAL_TARGET_SHARE,
    SHADED_BY_HINGE_DOOR,
    SUBTASKS_PER_EPISODE,
    collect_kitchen,
    episode_plan,
    make_collection_env,
)
from stp.data.generation import generate_dataset
from stp.data.kitchen import goal_vector_targets, kitchen_targets
from stp.data.sources import load_task_episodes
from stp.envs.kitchen import satisfied_task_count
from stp.envs.kitchen_controller import CartesianController
from stp.envs.kitchen_subtasks import (
    OPEN,
    STEP_BOUNDS,
    SUBTASKS,
    SubtaskScripts,
    SubtaskVariation,
    bounded,
    completed_subtasks,
)
from stp.tasks import get_task

PARTIAL = get_task("kitchen-partial")
MIXED = get_task("kitchen-mixed")
SMALL = 600  # transitions of the generated test files: two or three episodes


@pytest.fixture(scope="module")
def env():
    kitchen = make_collection_env()
    yield kitchen
    kitchen.close()


def reset_controller(env, gravity: bool = True) -> CartesianController:
    env.reset(seed=0)
    return CartesianController(env.model, env.data, env.robot_env.frame_skip, gravity=gravity)


def test_holding_a_pose_with_the_gravity_term_drifts_less_than_5_mm(env):
    controller = reset_controller(env)
    position, rotation = controller.pose()
    drift = []
    for _ in range(25):
        env.step(controller.action(position, rotation, OPEN))
        drift.append(np.linalg.norm(controller.pose()[0] - position))
    assert max(drift) < 0.005, max(drift)


@pytest.mark.parametrize("offset", [(0.15, 0.0, 0.0), (0.0, 0.15, 0.0), (0.0, 0.0, -0.15)])
def test_a_15_cm_cartesian_target_is_reached_within_1_cm(env, offset):
    controller = reset_controller(env)
    start, rotation = controller.pose()
    target = start + np.array(offset)
    errors = []
    for _ in range(20):
        action = controller.action(target, rotation, OPEN)
        assert np.all(np.abs(action) <= 1.0)
        env.step(action)
        errors.append(np.linalg.norm(controller.pose()[0] - target))
    assert max(errors[-5:]) < 0.01, errors


def run_script(env, script) -> tuple[bool, int]:
    """Step `env` with `script`'s actions (no noise); its result and its length."""
    steps = 0
    while True:
        try:
            action = next(script)
        except StopIteration as finished:
            return bool(finished.value), steps
        env.step(action)
        steps += 1


@pytest.mark.parametrize("task", SUBTASKS)
def test_each_subtask_script_does_its_subtask_and_no_other_within_its_bound(env, task):
    controller = reset_controller(env)
    scripts = SubtaskScripts(env.model, env.data, controller)
    assert completed_subtasks(env.data.qpos) == []
    done, steps = run_script(env, scripts.script(task, SubtaskVariation.none()))
    assert done and steps <= STEP_BOUNDS[task], (done, steps)
    assert completed_subtasks(env.data.qpos) == [task]


def test_an_attempt_past_its_bound_is_a_failure():
    def endless() -> Iterator[np.ndarray]:
        while True:
            yield np.zeros(9)

    script = bounded(endless(), 3)
    assert run_script(_NoEnv(), script) == (False, 3)


class _NoEnv:
    def step(self, action: np.ndarray) -> None:
        pass


def test_unknown_subtask_is_one_line_error(env):
    scripts = SubtaskScripts(env.model, env.data, reset_controller(env))
    with pytest.raises(ValueError, match=r"unknown kitchen subtask 'oven'; known: bottom burner"):
        scripts.script("oven", SubtaskVariation.none())


def test_plans_follow_d4rls_composition():
    rng = np.random.default_rng(0)
    partial = [episode_plan("partial", kitchen_targets(PARTIAL), rng) for _ in range(400)]
    mixed = [episode_plan("mixed", kitchen_targets(MIXED), rng) for _ in range(400)]
    for plan in partial + mixed:
        assert len(set(plan)) == len(plan) == SUBTASKS_PER_EPISODE
        assert set(plan) <= set(SUBTASKS)
        if "hinge cabinet" in plan:  # its open door blocks these
            shaded = [plan.index(t) for t in SHADED_BY_HINGE_DOOR if t in plan]
            assert all(i < plan.index("hinge cabinet") for i in shaded), plan
    exact = np.mean([set(p) == set(kitchen_targets(PARTIAL)) for p in partial])
    assert abs(exact - PARTIAL_TARGET_SHARE) < 0.07  # a share does exactly the targets
    in_mixed = [len(set(p) & set(kitchen_targets(MIXED))) for p in mixed]
    assert min(in_mixed) >= 1 and max(in_mixed) == 3  # some targets, never all four
    assert len({tuple(p) for p in partial}) > 100  # orders vary too
    with pytest.raises(ValueError, match="unknown kitchen dataset kind 'complete'"):
        episode_plan("complete", kitchen_targets(MIXED), rng)


@pytest.fixture(scope="module")
def partial_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("kitchen")
    return generate_dataset(PARTIAL, SMALL, seed=0, data_dir=folder, progress=False), folder


def test_generated_file_has_d4rls_layout_and_rewards(partial_file):
    path, _ = partial_file
    arrays, attrs = read_d4rl_arrays(path)
    assert set(arrays) == {"observations", "actions", "rewards", "terminals", "timeouts"}
    rows, actions, rewards = arrays["observations"], arrays["actions"], arrays["rewards"]
    assert rows.shape == (SMALL, 60) and actions.shape == (SMALL, 9)
    assert rows.dtype == actions.dtype == rewards.dtype == np.float32
    assert np.all(np.abs(actions) <= 1.0)
    targets = kitchen_targets(PARTIAL)
    # the goal vector is D4RL's, constant, naming the four targets
    assert np.all(rows[:, 30:] == rows[0, 30:])
    assert sorted(goal_vector_targets(rows[0, 30:])) == sorted(targets)
    # rewards: D4RL's own formula on each row (targets satisfied in that state)
    expected = [d4rl_kitchen_reward(row, targets) for row in rows]
    np.testing.assert_array_equal(rewards, expected)
    np.testing.assert_array_equal(rewards, satisfied_task_count(rows[:, :30], targets))
    assert rewards.max() >= 2  # the scripts did complete targets
    ends = np.flatnonzero(arrays["terminals"] | arrays["timeouts"])
    assert ends[-1] == SMALL - 1 and len(ends) >= 2
    assert attrs["task"] == "kitchen-partial" and "scripted" in attrs["generator"]
    assert "not D4RL's human demonstrations" in attrs["note"]
    # the software that made it: another MuJoCo makes other data from the same seed
    versions = json.loads(attrs["versions"])
    assert versions["mujoco"] == mujoco.__version__ and versions["numpy"] == np.__version__


def test_generated_file_loads_as_a_d4rl_kitchen_file(partial_file):
    path, folder = partial_file
    episodes = load_task_episodes(PARTIAL, num_transitions=SMALL, data_dir=folder)
    arrays, _ = read_d4rl_arrays(path)
    np.testing.assert_array_equal(episodes.observations, arrays["observations"][:, :30])
    np.testing.assert_array_equal(episodes.rewards, arrays["rewards"])
    assert episodes.num_transitions == SMALL and episodes.action_dim == 9


def test_same_seed_same_file_other_seed_differs(partial_file, tmp_path):
    path, _ = partial_file
    first, _ = read_d4rl_arrays(path)
    again, _ = read_d4rl_arrays(generate_dataset(PARTIAL, SMALL, 0, tmp_path, progress=False))
    for key in first:
        np.testing.assert_array_equal(again[key], first[key], err_msg=key)
    other, _ = collect_kitchen(kitchen_targets(PARTIAL), "partial", 50, seed=1, progress=False)
    assert not np.array_equal(other["actions"], first["actions"][:50])


def test_mixed_data_never_satisfy_all_four_targets():
    arrays, collection = collect_kitchen(
        kitchen_targets(MIXED), "mixed", SMALL, seed=0, progress=False
    )
    assert arrays["rewards"].max() < 4
    assert all(len(set(p) & set(kitchen_targets(MIXED))) < 4 for p in collection.planned)
    assert sum(collection.successes.values()) >= 3  # subtasks got done on the way
