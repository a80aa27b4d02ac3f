"""D4RL-style locomotion data: the SAC behaviour policy, its replay file, medium collection."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stp.data.d4rl import load_d4rl, read_d4rl_arrays, read_d4rl_attrs
from stp.data.episodes import DatasetError
from stp.data.generate.locomotion import (
    BehaviourConfig,
    behaviour_policy_path,
    collect_with_policy,
    dataset_score,
    load_behaviour_policy,
)
from stp.data.generation import default_num_transitions, generate_dataset
from stp.data.paths import generated_dataset_path
from stp.data.sources import load_task_episodes
from stp.tasks import get_task

HOPPER = get_task("hopper-medium")
REPLAY = get_task("hopper-medium-replay")
SAC_STEPS = 300  # the tiny_hopper fixture's SAC budget
MEDIUM_STEPS = 500  # and its hopper-medium size


@pytest.fixture
def root(tiny_hopper) -> Path:
    """A data dir where hopper-medium was generated: policy trained, replay written."""
    assert tiny_hopper.sac.max_sac_steps == SAC_STEPS and tiny_hopper.medium_steps == MEDIUM_STEPS
    return tiny_hopper.root


def assert_episodes_are_contiguous(arrays: dict[str, np.ndarray]) -> None:
    """Inside an episode, each step starts where the previous one ended."""
    ends = arrays["terminals"] | arrays["timeouts"]
    inside = ~ends[:-1]
    np.testing.assert_array_equal(
        arrays["next_observations"][:-1][inside], arrays["observations"][1:][inside]
    )
    assert ends[-1], "the last step must close its episode"
    assert not (arrays["terminals"] & arrays["timeouts"]).any()


def test_training_saves_policy_record_and_replay_file(root: Path) -> None:
    policy = behaviour_policy_path(HOPPER, 0, root)
    assert policy.is_file()
    record = json.loads(policy.with_suffix(".json").read_text())
    assert record["sac_steps"] == SAC_STEPS and record["reached_target"] is False
    assert [step for step, _ in record["evaluations"]] == [150, 300]
    assert record["config"]["max_sac_steps"] == SAC_STEPS

    replay_path = generated_dataset_path("hopper-medium-replay", None, 0, root)
    arrays, attrs = read_d4rl_arrays(replay_path)
    assert len(arrays["rewards"]) == SAC_STEPS  # every transition of the run, in order
    assert attrs["sac_steps"] == SAC_STEPS and attrs["task"] == "hopper-medium-replay"
    assert json.loads(attrs["versions"])["stable-baselines3"] is not None  # SAC made it
    assert_episodes_are_contiguous(arrays)
    assert np.abs(arrays["actions"]).max() <= 1.0  # unscaled back to the env's bounds
    assert arrays["observations"].shape == (SAC_STEPS, 11)


def test_medium_file_has_d4rl_layout_and_exact_size(root: Path) -> None:
    path = generated_dataset_path("hopper-medium", MEDIUM_STEPS, 0, root)
    arrays, attrs = read_d4rl_arrays(path)
    assert {k: v.shape for k, v in arrays.items()} == {
        "observations": (MEDIUM_STEPS, 11),
        "next_observations": (MEDIUM_STEPS, 11),
        "actions": (MEDIUM_STEPS, 3),
        "rewards": (MEDIUM_STEPS,),
        "terminals": (MEDIUM_STEPS,),
        "timeouts": (MEDIUM_STEPS,),
        "infos/qpos": (MEDIUM_STEPS, 6),
        "infos/qvel": (MEDIUM_STEPS, 6),
    }
    assert_episodes_are_contiguous(arrays)
    assert arrays["terminals"].any(), "an untrained hopper falls within 500 steps"
    assert np.isfinite(attrs["behaviour_score"])
    episodes = load_d4rl(path)
    assert episodes.num_transitions == MEDIUM_STEPS and episodes.terminals.sum() > 0


def test_collection_is_deterministic_per_seed(root: Path) -> None:
    model = load_behaviour_policy(behaviour_policy_path(HOPPER, 0, root))
    first = collect_with_policy(model, HOPPER, 200, seed=5, num_envs=3, progress=False)
    again = collect_with_policy(model, HOPPER, 200, seed=5, num_envs=3, progress=False)
    other = collect_with_policy(model, HOPPER, 200, seed=6, num_envs=3, progress=False)
    for key in first:
        np.testing.assert_array_equal(first[key], again[key])
    assert not np.array_equal(first["observations"], other["observations"])


def test_medium_reuses_the_saved_policy(root: Path, tiny_hopper) -> None:
    policy = behaviour_policy_path(HOPPER, 0, root)
    before = policy.stat().st_mtime_ns
    generate_dataset(HOPPER, 100, seed=0, data_dir=root, progress=False, behaviour=tiny_hopper.sac)
    assert policy.stat().st_mtime_ns == before
    assert generated_dataset_path("hopper-medium", 100, 0, root).is_file()


def test_replay_task_loads_and_refuses_a_size(root: Path) -> None:
    assert default_num_transitions(REPLAY) is None and default_num_transitions(HOPPER) == 1_000_000
    episodes = load_task_episodes(REPLAY, data_dir=root)
    assert episodes.num_transitions == SAC_STEPS
    with pytest.raises(DatasetError, match="drop --num-transitions"):
        generate_dataset(REPLAY, 1000, seed=0, data_dir=root, progress=False)


def test_replay_missing_beside_its_policy_is_refused(root: Path, tmp_path: Path) -> None:
    policy = behaviour_policy_path(HOPPER, 0, root)
    copy = behaviour_policy_path(HOPPER, 0, tmp_path)
    copy.parent.mkdir(parents=True)
    copy.write_bytes(policy.read_bytes())
    with pytest.raises(DatasetError, match="delete that policy"):
        generate_dataset(REPLAY, seed=0, data_dir=tmp_path, progress=False)
    assert copy.read_bytes() == policy.read_bytes()  # nothing of the user's was touched


def test_missing_generated_file_names_the_command(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="stp data generate hopper-medium-replay --seed 3"):
        load_task_episodes(REPLAY, data_dir=tmp_path, seed=3)


def test_dataset_score_counts_complete_episodes_only() -> None:
    # Episode 1 falls after 2 steps (return 3), episode 2 is cut by the data's end.
    arrays = {
        "rewards": np.array([1.0, 2.0, 100.0, 100.0]),
        "terminals": np.array([False, True, False, False]),
        "timeouts": np.array([False, False, False, True]),
    }
    assert dataset_score(arrays, HOPPER) == pytest.approx(HOPPER.normalize_score(3.0))
    arrays["terminals"][1] = False
    assert np.isnan(dataset_score(arrays, HOPPER))


def test_generated_files_record_their_generator(root: Path) -> None:
    attrs = read_d4rl_attrs(generated_dataset_path("hopper-medium", MEDIUM_STEPS, 0, root))
    assert "hopper-sac-seed0.zip" in attrs["generator"] and attrs["task"] == "hopper-medium"


def test_killed_sac_training_resumes_from_its_checkpoint(tmp_path: Path, monkeypatch) -> None:
    from stp.data.generate import locomotion

    config = BehaviourConfig(
        max_sac_steps=300,
        eval_every=150,
        eval_episodes=1,
        learning_starts=100,
        checkpoint_every=100,
    )
    evaluate = locomotion.evaluate_policy_score

    def crash_at_300(model, task, episodes, seed, deterministic=False):
        if model.num_timesteps == 300:
            raise KeyboardInterrupt  # killed before the run could finish
        return evaluate(model, task, episodes, seed, deterministic)

    monkeypatch.setattr(locomotion, "evaluate_policy_score", crash_at_300)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(REPLAY, seed=0, data_dir=tmp_path, progress=False, behaviour=config)
    policy = behaviour_policy_path(HOPPER, 0, tmp_path)
    assert not policy.exists()
    assert sorted(p.name for p in policy.parent.iterdir()) == [
        "hopper-sac-seed0.partial-buffer.pkl",
        "hopper-sac-seed0.partial.json",
        "hopper-sac-seed0.partial.zip",
    ]
    monkeypatch.setattr(locomotion, "evaluate_policy_score", evaluate)
    generate_dataset(REPLAY, seed=0, data_dir=tmp_path, progress=False, behaviour=config)
    record = json.loads(policy.with_suffix(".json").read_text())
    assert [step for step, _ in record["evaluations"]] == [150, 300]  # 150 came from before
    arrays, _ = read_d4rl_arrays(generated_dataset_path("hopper-medium-replay", None, 0, tmp_path))
    assert len(arrays["rewards"]) == 300  # 200 restored from the checkpoint + 100 new
    assert arrays["timeouts"][199]  # the episode cut by the kill ends there
    assert_episodes_are_contiguous(arrays)
    assert sorted(p.name for p in policy.parent.iterdir()) == [
        "hopper-sac-seed0.json",
        "hopper-sac-seed0.zip",
    ]


def test_a_kill_between_checkpoint_writes_resumes_at_the_models_step(
    tmp_path: Path, monkeypatch
) -> None:
    """The second checkpoint's record and buffer are written, its model is not: the run
    resumes from the first checkpoint's model, with the buffer and record cut back to it."""
    from stp.data.generate import sac_runs

    config = BehaviourConfig(
        max_sac_steps=300, eval_every=150, eval_episodes=1, learning_starts=100,
        checkpoint_every=100,
    )  # fmt: skip
    write = sac_runs.atomic_write
    model_saves = []

    def killed_at_the_second_model_save(path, save, suffix=""):
        if path.name.endswith(".partial.zip"):
            model_saves.append(path)
            if len(model_saves) == 2:
                raise KeyboardInterrupt
        return write(path, save, suffix)

    monkeypatch.setattr(sac_runs, "atomic_write", killed_at_the_second_model_save)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(REPLAY, seed=0, data_dir=tmp_path, progress=False, behaviour=config)
    policy = behaviour_policy_path(HOPPER, 0, tmp_path)
    record_at_kill = json.loads(policy.with_name(f"{policy.stem}.partial.json").read_text())
    assert [step for step, _ in record_at_kill["evaluations"]] == [150]  # ahead of the model
    monkeypatch.setattr(sac_runs, "atomic_write", write)
    generate_dataset(REPLAY, seed=0, data_dir=tmp_path, progress=False, behaviour=config)
    record = json.loads(policy.with_suffix(".json").read_text())
    assert [step for step, _ in record["evaluations"]] == [150, 300]  # 150 evaluated again
    arrays, _ = read_d4rl_arrays(generated_dataset_path("hopper-medium-replay", None, 0, tmp_path))
    assert len(arrays["rewards"]) == 300  # 100 from the model's checkpoint + 200 new
    assert arrays["timeouts"][99]  # the episode cut at the model's step ends there
    assert_episodes_are_contiguous(arrays)


def test_a_policy_short_of_its_target_is_reported(root: Path, tiny_hopper, capsys) -> None:
    generate_dataset(HOPPER, 50, seed=0, data_dir=root, progress=False, behaviour=tiny_hopper.sac)
    err = capsys.readouterr().err
    assert "hopper-sac-seed0.zip stopped at score" in err and "short of its target" in err
