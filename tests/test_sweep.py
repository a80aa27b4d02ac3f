"""The benchmark sweep (benchmarks/sweep.py): its variants, records and cache, and on a local
Ray instance the same records as without Ray."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from stp.runs.config import TrainConfig

ray = pytest.importorskip("ray")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import sweep as sweeps  # noqa: E402
from _jobs import LocalJobs, Needs, RayJobs  # noqa: E402


class CountedRayJobs(RayJobs):
    """RayJobs that keeps what it submitted: proof the jobs were Ray tasks, and their needs."""

    def __init__(self, **init: Any):
        super().__init__(**init)
        self.submitted: list[tuple[str, Needs, Any]] = []

    def submit(self, job, *args, needs=Needs()):  # noqa: B008
        handle = super().submit(job, *args, needs=needs)
        self.submitted.append((job.__name__, needs, handle))
        return handle


def test_a_tiny_sweep_on_ray_gives_the_records_of_a_local_one(
    tiny_config: TrainConfig, tmp_path: Path
):
    base = dataclasses.replace(tiny_config, checkpoint_every=20)
    variants = ["stp-k1", "stp-k1-no-warm-start"]  # K = 1: the quickest evaluations
    sweep = sweeps.Sweep(["maze2d-umaze"], [0, 1], variants, 20, 1, 0, tmp_path / "ray")
    jobs = CountedRayJobs(num_cpus=2, include_dashboard=False)
    try:
        on_ray = sweeps.run_sweep(sweep, jobs, "cpu", Needs(cpus=1), base)
    finally:
        jobs.close()
    here = sweeps.run_sweep(
        dataclasses.replace(sweep, root=tmp_path / "local"), LocalJobs(), base=base
    )

    kinds = [name for name, _, _ in jobs.submitted]
    assert kinds == ["prepared_data"] + ["trained_run"] * 2 + ["evaluated"] * 4
    assert all(isinstance(handle, ray.ObjectRef) for _, _, handle in jobs.submitted)
    assert all(needs == Needs(cpus=1, gpus=0) for _, needs, _ in jobs.submitted)
    # 1 task x 2 variants x 2 protocols, each over both seeds; identical to the local sweep.
    assert [(r["variant"], r["protocol"], r["seeds"]) for r in on_ray] == [
        (v, p, 2) for v in variants for p in ("d4rl", "sticky")
    ]
    # Each run's own training time (from its log.csv) is in the record, and differs.
    assert all(r["train_seconds"] > 0 for r in on_ray + here)
    timeless = ("date", "train_seconds")
    drop_time = [{k: v for k, v in r.items() if k not in timeless} for r in on_ray]
    assert drop_time == [{k: v for k, v in r.items() if k not in timeless} for r in here]
    assert sorted(p.name for p in (tmp_path / "ray").iterdir()) == [
        "maze2d-umaze-seed0",
        "maze2d-umaze-seed1",
    ]
    sizes = (base.model.hidden, base.model.depth)
    assert all((r["width"], r["depth"]) == sizes for r in on_ray)  # the runs' own DiT
    # Each run is stamped with the file the sweep generated, and the records say which.
    from stp.data.d4rl import d4rl_fingerprint

    data_file = sweeps.prepared_data(base)
    assert {r["data_fingerprint"] for r in on_ray + here} == {d4rl_fingerprint(data_file)}


@pytest.mark.parametrize("algo", ["bc", "iql", "td3bc"])
def test_a_baseline_variant_gives_records_beside_stp_s_from_its_cached_evaluations(
    algo: str, tiny_config: TrainConfig, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import numpy as np
    from _d3rlpy import BaselineResult, baseline_dir
    from _d3rlpy_recipe import RECIPE_FILE, baseline_recipe

    from stp.evaluation.scores import summarize
    from stp.tasks import get_task

    task = get_task("maze2d-umaze")
    calls = []

    def fake_baseline(name, algo, steps, seed, episodes, root, episode_seed):
        calls.append((name, algo, steps, seed, episodes, episode_seed))
        out = baseline_dir(name, algo, steps, seed, root)  # what d3rlpy_train.py leaves
        out.mkdir(parents=True)
        recipe = baseline_recipe(algo, task.domain, steps)
        (out / RECIPE_FILE).write_text(json.dumps(recipe))
        rewards = np.zeros((episodes, task.episode_length))
        rewards[:, -(10 + seed) :] = 1.0  # seed s: the last 10 + s steps rewarded
        seconds = 60.0 * (1 + seed)  # d3rlpy's fit() time
        return BaselineResult(summarize(task, rewards, np.ones(episodes, bool)), seconds, 0.0)

    monkeypatch.setattr(sweeps, "evaluate_baseline", fake_baseline)
    sweep = sweeps.Sweep(["maze2d-umaze"], [0, 1], [algo], 20, 2, 1000, tmp_path, 300)
    records = sweeps.run_sweep(sweep, LocalJobs(), base=tiny_config)
    again = sweeps.run_sweep(sweep, LocalJobs(), base=tiny_config)  # from the cache

    assert calls == [("maze2d-umaze", algo, 300, s, 2, 1000) for s in (0, 1)]
    assert records == again
    assert [(r["variant"], r["protocol"], r["seeds"]) for r in records] == [
        (algo, "d4rl", 2),
        (algo, "sticky", 2),
    ]
    expected = [task.normalize_score(10 + s) for s in (0, 1)]
    assert records[0]["per_seed"] == [round(v, 2) for v in expected]
    assert records[0]["preset"] == "d3rlpy" and records[0]["train_steps"] == 300
    assert records[0]["episode_seeds"] == "1000..1001"
    assert records[0]["train_seconds"] == 90.0  # the mean over seeds
    assert not any(p.name.startswith("maze2d-umaze-seed") for p in tmp_path.iterdir())


def test_variants_that_train_differently_get_their_own_run(tmp_path: Path):
    plain = sweeps.train_config("maze2d-umaze", 1, 100, tmp_path)
    weighted = sweeps.train_config("maze2d-umaze", 1, 100, tmp_path, "stp-position-weight-10")
    arrivals = sweeps.train_config("maze2d-umaze", 1, 100, tmp_path, "stp-arrivals")
    assert plain.run_dir == tmp_path / "maze2d-umaze-seed1"
    assert weighted.run_dir == tmp_path / "maze2d-umaze-xy10-seed1"
    assert arrivals.run_dir == tmp_path / "maze2d-umaze-arrivals-seed1"
    assert (plain.objective.position_weight, weighted.objective.position_weight) == (1.0, 10.0)
    assert weighted.data == plain.data and arrivals.objective == plain.objective
    assert (plain.data.maze_paths, arrivals.data.maze_paths) == ("goal", "arrivals")
    h = sweeps.train_config("maze2d-umaze", 1, 100, tmp_path, "stp-id256")
    assert h.run_dir == tmp_path / "maze2d-umaze-id256-seed1"
    assert (h.id_batch_size, h.id_lr, plain.id_batch_size, plain.id_lr) == (256, 1e-3, None, None)
    leaning = sweeps.train_config("hopper-medium", 1, 100, tmp_path, "stp-return-weight-2")
    assert leaning.run_dir == tmp_path / "hopper-medium-rw2-seed1"
    assert (leaning.objective.return_weight, plain.objective.return_weight) == (2.0, 0.0)
    # The task's own critic target, and the other one by name
    hopper = sweeps.train_config("hopper-medium", 1, 100, tmp_path)
    plain_target = sweeps.train_config("hopper-medium", 1, 100, tmp_path, "stp-no-timeout-tail")
    assert (hopper.timeout_tail, plain_target.timeout_tail) == ("mean", "none")
    assert plain_target.run_dir == tmp_path / "hopper-medium-no-tail-seed1"
    assert sweeps.split_variant("stp-no-timeout-tail-no-warm-start") == (
        "stp-no-timeout-tail", sweeps.VARIANTS["stp-no-warm-start"]
    )  # fmt: skip
    # A planner-only variant plays the default run.
    assert sweeps.train_config("maze2d-umaze", 1, 100, tmp_path, "stp-k1") == plain
    wide = sweeps.train_config("maze2d-umaze", 1, 100, tmp_path, "stp-id256", width=128)
    assert (wide.model.hidden, wide.id_batch_size, wide.run_dir) == (128, 256, h.run_dir)


def test_records_merge_by_start_rule_and_environment(tmp_path: Path):
    """A record replaces only the one with the same key, start rule and environment
    included; Maze2D records carry no environment and AntMaze's no start rule."""
    path = tmp_path / "maze2d.json"
    base = {"task": "maze2d-umaze", "variant": "stp", "protocol": "d4rl",
            "episode_seeds": "0..49", "train_steps": 6000}  # fmt: skip
    old = {**base, "starts": "pointmaze", "score_mean": 144.7}
    ant = {**base, "task": "antmaze-medium-play", "env": "d4rl", "score_mean": 74.7}
    sweeps.merge([old, ant], path)
    sweeps.merge([{**base, "starts": "d4rl", "score_mean": 150.0}], path)
    sweeps.merge([{**base, "starts": "d4rl", "score_mean": 154.8}], path)
    records = json.loads(path.read_text())
    scores = {(r["task"], r.get("starts")): r["score_mean"] for r in records}
    assert scores == {
        ("maze2d-umaze", "pointmaze"): 144.7,
        ("antmaze-medium-play", None): 74.7,
        ("maze2d-umaze", "d4rl"): 154.8,
    }
    assert len(records) == 3
    sweeps.merge([{**base, "starts": "d4rl", "width": 128, "score_mean": 160.0}], path)
    assert len(json.loads(path.read_text())) == 4  # another width: another measurement


def test_kitchen_reference_records_say_their_data_are_scripted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import numpy as np

    from stp.evaluation.scores import summarize
    from stp.tasks import get_task

    kitchen = get_task("kitchen-mixed")

    def fake_reference(task, policy, episodes, seed):
        rewards = np.zeros((episodes, kitchen.episode_length))
        rewards[:, :3] = 1.0  # three targets done in every episode
        return summarize(task, rewards, np.zeros(episodes, bool))

    monkeypatch.setattr(sweeps, "reference_summary", fake_reference)
    sweep = sweeps.Sweep(["kitchen-mixed"], [0], ["expert"], None, 2, 0, tmp_path)
    (record,) = sweeps.run_sweep(sweep, LocalJobs())
    assert record["variant"] == "expert" and record["preset"] == "reference"
    assert record["data"] == "scripted" and record["score_mean"] == 75.0
    assert record["success_rate"] is None  # the kitchen reports no success
    assert "starts" not in record and "env" not in record
    assert list(tmp_path.iterdir()) == []  # nothing trained, nothing generated


def test_locomotion_records_carry_their_data_s_behaviour_score(tmp_path: Path):
    import h5py

    data = tmp_path / "hopper-medium.hdf5"
    with h5py.File(data, "w") as f:
        f.attrs["behaviour_score"] = 68.9137
    result = {"score_mean": 80.0, "episodes": 2, "success_rate": None, "train_step": 100}
    sweep = sweeps.Sweep(["hopper-medium"], [0], ["stp"], 100, 2, 0, tmp_path)
    (hopper,) = sweeps.records("hopper-medium", "stp", [result], sweep, data_file=data)
    assert hopper["data_behaviour_score"] == 68.91
    (maze,) = sweeps.records("maze2d-umaze", "stp", [result], sweep, data_file=data)
    assert "data_behaviour_score" not in maze  # a locomotion file's reference only
    (user,) = sweeps.records("hopper-medium", "stp", [result], sweep, data_file=None)
    assert "data_behaviour_score" not in user


def test_a_training_variant_joins_a_planner_variant_by_name(tmp_path: Path):
    trained, planner = sweeps.split_variant("stp-id64-no-warm-start")
    assert trained == "stp-id64" and planner == sweeps.VARIANTS["stp-no-warm-start"]
    assert sweeps.split_variant("stp-k1") == ("stp", sweeps.VARIANTS["stp-k1"])
    h = sweeps.train_config("antmaze-medium-play", 0, 100, tmp_path, trained)
    assert h.run_dir == tmp_path / "antmaze-medium-play-id64-seed0"
    assert (h.id_batch_size, h.id_lr) == (TrainConfig.batch_size, TrainConfig.lr)
    for unknown in ("stp-id64-id256", "stp-id64-arrivals", "stp-id64-nothing"):
        with pytest.raises(ValueError, match="unknown variant"):
            sweeps.split_variant(unknown)


def test_a_kitchen_baseline_trains_on_the_30_dim_state_the_environment_observes(
    user_data, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import _d3rlpy
    import numpy as np

    from stp.data.d4rl import load_d4rl
    from stp.data.sources import load_task_episodes
    from stp.tasks import get_task

    monkeypatch.setenv("D4RL_DATASET_DIR", str(user_data.d4rl_dir))
    file = _d3rlpy.baseline_training_file("kitchen-mixed", tmp_path, source="d4rl")
    written, loaded = load_d4rl(file), load_task_episodes(get_task("kitchen-mixed"), "d4rl")
    assert written.obs_dim == 30  # D4RL's 60-dim rows end in the goal the env omits
    for key in ("observations", "actions", "rewards", "terminals", "starts", "lengths"):
        np.testing.assert_array_equal(getattr(written, key), getattr(loaded, key))


def _empty_training_file(task_name: str, out: Path) -> Path:
    out.mkdir(parents=True)
    (out / "data.hdf5").write_bytes(b"")
    return out / "data.hdf5"


def test_a_baseline_reads_the_written_episodes_and_deletes_them_once_trained(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import _d3rlpy

    commands = []
    monkeypatch.setattr(_d3rlpy, "D3RLPY_PYTHON", tmp_path)  # exists: no venv needed
    monkeypatch.setattr(_d3rlpy.subprocess, "run", lambda c, check: commands.append(c))

    monkeypatch.setattr(_d3rlpy, "baseline_training_file", _empty_training_file)
    out = _d3rlpy.trained_policy("antmaze-medium-play", "iql", 10, 0, tmp_path)
    (command,) = commands
    assert command[command.index("--data") + 1] == str(out / "data.hdf5")
    assert command[command.index("--domain") + 1] == "antmaze"  # IQL's AntMaze settings
    assert not (out / "data.hdf5").exists()


def test_a_cached_baseline_is_reused_only_under_the_recipe_it_was_trained_with(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import _d3rlpy
    from _d3rlpy_recipe import RECIPE_FILE, StaleBaselineError, baseline_recipe

    commands = []
    monkeypatch.setattr(_d3rlpy, "D3RLPY_PYTHON", tmp_path)
    monkeypatch.setattr(_d3rlpy.subprocess, "run", lambda c, check: commands.append(c))
    out = _d3rlpy.baseline_dir("hopper-medium", "iql", 10, 0, tmp_path)
    out.mkdir()
    (out / "policy.pt").write_bytes(b"")
    recipe = baseline_recipe("iql", "locomotion", 10)

    with pytest.raises(StaleBaselineError, match=r"has no recipe\.json"):
        _d3rlpy.trained_policy("hopper-medium", "iql", 10, 0, tmp_path)
    (out / RECIPE_FILE).write_text(json.dumps(recipe))
    assert _d3rlpy.trained_policy("hopper-medium", "iql", 10, 0, tmp_path) == out
    (out / RECIPE_FILE).write_text(json.dumps({**recipe, "expectile": 0.9, "return_scale": None}))
    with pytest.raises(StaleBaselineError, match=r"\(expectile, return_scale differ"):
        _d3rlpy.trained_policy("hopper-medium", "iql", 10, 0, tmp_path)
    assert commands == []  # never retrained over the cached policy


def _small_d4rl_file(path: Path, seed: int) -> Path:
    import numpy as np

    from stp.data.d4rl import write_d4rl

    rng = np.random.default_rng(seed)
    arrays = {"observations": rng.normal(size=(5, 11)), "actions": rng.normal(size=(5, 3))}
    arrays |= {"rewards": np.ones(5), "terminals": np.zeros(5, bool)}
    return write_d4rl(path, arrays)


def test_a_cached_baseline_trained_on_another_file_is_refused_with_both_fingerprints(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import _d3rlpy
    from _d3rlpy_recipe import RECIPE_FILE, baseline_recipe
    from _data_stamp import StaleDataError, stamped_fingerprint

    from stp.data.d4rl import d4rl_fingerprint
    from stp.data.generation import generated_file
    from stp.tasks import get_task

    monkeypatch.setenv("STP_DATA_DIR", str(tmp_path / "data"))
    _, file = generated_file(get_task("hopper-medium"), None, 0, None)
    file.parent.mkdir()
    _small_d4rl_file(file, seed=0)

    def d3rlpy_train(command: list[str], check: bool) -> None:  # what d3rlpy_train.py leaves
        out = Path(command[command.index("--out") + 1])
        (out / "policy.pt").write_bytes(b"")
        (out / RECIPE_FILE).write_text(json.dumps(baseline_recipe("iql", "locomotion", 10)))

    monkeypatch.setattr(_d3rlpy, "D3RLPY_PYTHON", tmp_path)
    monkeypatch.setattr(_d3rlpy.subprocess, "run", d3rlpy_train)
    monkeypatch.setattr(_d3rlpy, "baseline_training_file", _empty_training_file)
    out = _d3rlpy.trained_policy("hopper-medium", "iql", 10, 0, tmp_path)
    first = stamped_fingerprint(out)
    assert first == d4rl_fingerprint(file)
    assert _d3rlpy.trained_policy("hopper-medium", "iql", 10, 0, tmp_path) == out  # same file

    _small_d4rl_file(file, seed=1)  # the file made again, with other data
    with pytest.raises(StaleDataError, match=rf"another .*\(data fingerprint {first}, the file"):
        _d3rlpy.trained_policy("hopper-medium", "iql", 10, 0, tmp_path)
    sweep = sweeps.Sweep(["hopper-medium"], [0], ["iql"], 20, 2, 0, tmp_path, 10)
    (out / "eval-n2-seed0.json").write_text(json.dumps({"score": 1.0}))
    with pytest.raises(StaleDataError, match="delete the folder to retrain it on this file"):
        sweeps.baseline_evaluated("hopper-medium", "iql", 0, sweep, tmp_path, file)


def test_a_finished_unstamped_run_is_stamped_only_if_its_checkpoint_saw_the_file_s_data(
    tiny_config: TrainConfig, tiny_run: Path, monkeypatch: pytest.MonkeyPatch
):
    import _stp_runs
    from _data_stamp import StaleDataError, stamped_fingerprint

    from stp.data.d4rl import d4rl_fingerprint
    from stp.runs.config import resolve_config

    config = resolve_config(tiny_config)
    data_file = sweeps.prepared_data(tiny_config)
    assert data_file is not None and stamped_fingerprint(tiny_run) is None  # `stp train`'s
    assert _stp_runs.train_or_reuse(config, data_file=data_file) == tiny_run
    assert stamped_fingerprint(tiny_run) == d4rl_fingerprint(data_file)

    (tiny_run / "data_file.json").unlink()
    checkpoint = _stp_runs.load_checkpoint
    monkeypatch.setattr(  # a checkpoint that trained on other episodes
        _stp_runs,
        "load_checkpoint",
        lambda path: {"meta": {**checkpoint(path)["meta"], "data_fingerprint": "0" * 16}},
    )
    with pytest.raises(StaleDataError, match=r"trained on other data than .* holds now"):
        _stp_runs.train_or_reuse(config, data_file=data_file)
    assert stamped_fingerprint(tiny_run) is None


def test_a_record_carries_the_data_fingerprint_only_when_every_seed_is_stamped_with_it():
    result = {"score_mean": 10.0, "episodes": 2, "train_step": 5, "success_rate": None}
    sweep = sweeps.Sweep(["kitchen-mixed"], [0, 1], ["bc"], 5, 2, 0, None, 5)
    stamped = [{**result, "data_fingerprint": "ab12"}] * 2
    (record,) = sweeps.records("kitchen-mixed", "bc", stamped, sweep)
    assert record["data_fingerprint"] == "ab12"
    one_unknown = [stamped[0], {**result, "data_fingerprint": None}]
    (record,) = sweeps.records("kitchen-mixed", "bc", one_unknown, sweep)
    assert "data_fingerprint" not in record


def test_a_cached_baseline_evaluation_is_refused_under_another_recipe(tmp_path: Path):
    from _d3rlpy_recipe import RECIPE_FILE, StaleBaselineError, baseline_recipe

    sweep = sweeps.Sweep(["kitchen-mixed"], [0], ["bc"], 20, 2, 0, tmp_path, 300)
    out = sweeps.baseline_dir("kitchen-mixed", "bc", 300, 0, tmp_path)
    out.mkdir()
    (out / "eval-n2-seed0.json").write_text(json.dumps({"score": 1.0}))
    (out / RECIPE_FILE).write_text(json.dumps({**baseline_recipe("bc", "kitchen", 300), "x": 1}))
    with pytest.raises(StaleBaselineError, match="x differ"):
        sweeps.baseline_evaluated("kitchen-mixed", "bc", 0, sweep, tmp_path, None)
    (out / RECIPE_FILE).write_text(json.dumps(baseline_recipe("bc", "kitchen", 300)))
    assert sweeps.baseline_evaluated("kitchen-mixed", "bc", 0, sweep, tmp_path, None) == {
        "score": 1.0,
        "data_fingerprint": None,  # not stamped: trained without the sweep's stamp
    }


def test_the_recipes_give_each_algorithm_its_paper_s_settings_per_domain():
    from _d3rlpy_recipe import baseline_recipe

    iql = {d: baseline_recipe("iql", d, 1000) for d in ("locomotion", "antmaze", "kitchen")}
    assert [(r["expectile"], r["weight_temp"]) for r in iql.values()] == [
        (0.7, 3.0),
        (0.9, 10.0),
        (0.7, 0.5),
    ]
    assert iql["locomotion"]["return_scale"] == 1000.0
    assert iql["locomotion"]["actor_cosine_steps"] == 1000
    assert iql["antmaze"]["reward_shift"] == -1.0 and iql["kitchen"]["actor_dropout"] == 0.1
    assert baseline_recipe("td3bc", "locomotion", 1000)["alpha"] == 2.5
    with pytest.raises(ValueError, match="unknown baseline 'cql'"):
        baseline_recipe("cql", "locomotion", 1000)


def test_a_failed_baseline_still_deletes_its_training_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import _d3rlpy

    def failing(command: list[str], check: bool) -> None:
        raise subprocess.CalledProcessError(1, command)

    monkeypatch.setattr(_d3rlpy, "D3RLPY_PYTHON", tmp_path)
    monkeypatch.setattr(_d3rlpy.subprocess, "run", failing)
    monkeypatch.setattr(_d3rlpy, "baseline_training_file", _empty_training_file)
    with pytest.raises(subprocess.CalledProcessError):
        _d3rlpy.trained_policy("antmaze-medium-play", "iql", 10, 0, tmp_path)
    assert not (
        _d3rlpy.baseline_dir("antmaze-medium-play", "iql", 10, 0, tmp_path) / "data.hdf5"
    ).exists()


def test_a_sweep_over_other_training_seeds_writes_beside_the_record(tmp_path: Path):
    path = tmp_path / "antmaze.json"
    base = {"task": "antmaze-large-play", "variant": "stp-no-warm-start", "protocol": "d4rl",
            "episode_seeds": "0..49", "train_steps": 24000, "env": "d4rl"}  # fmt: skip
    sweeps.merge([{**base, "training_seeds": [0, 1, 2], "score_mean": 95.3}], path)
    sweeps.merge([{**base, "training_seeds": [1], "score_mean": 98.0}], path)
    sweeps.merge([{**base, "training_seeds": [0, 1, 2], "score_mean": 96.0}], path)  # rerun
    records = json.loads(path.read_text())
    assert sorted((r["training_seeds"], r["score_mean"]) for r in records) == [
        ([0, 1, 2], 96.0),
        ([1], 98.0),
    ]


def test_a_second_sweep_waits_for_an_evaluation_in_progress_and_reads_it(
    tiny_run: Path, monkeypatch: pytest.MonkeyPatch
):
    import threading

    import _stp_runs
    from filelock import FileLock

    from stp.runs.run_dir import RunPaths, trained_step

    calls = []
    monkeypatch.setattr(_stp_runs, "evaluate_run", lambda *a, **k: calls.append(a))
    planner = sweeps.PlannerConfig(sampling_steps=1).resolve(sweeps.get_task("maze2d-umaze"))
    cached = RunPaths(tiny_run).evaluation(planner.label(), trained_step(tiny_run), 3, 7)
    cached.parent.mkdir(parents=True, exist_ok=True)
    results = []
    with FileLock(str(cached.with_suffix(".lock"))):  # the first sweep, evaluating
        second = threading.Thread(
            target=lambda: results.append(_stp_runs.evaluated(tiny_run, planner, 3, 7))
        )
        second.start()
        second.join(timeout=1.0)
        assert second.is_alive() and not calls  # it waits rather than evaluating too
        cached.write_text(json.dumps({"score_mean": 12.5, "starts": "d4rl"}))
    second.join(timeout=10)
    assert not calls and results[0]["score_mean"] == 12.5


def test_a_cached_state_value_evaluation_is_redone_when_another_v_ranks(
    tiny_run: Path, monkeypatch: pytest.MonkeyPatch
):
    import _stp_runs

    from stp.runs.run_dir import RunPaths, trained_step

    trained = {"config": {"steps": 20, "expectile": 0.5, "checkpoint_every": 10}, "step": 20}
    monkeypatch.setattr(_stp_runs, "train_value", lambda *a, **k: Path("v.pt"))
    monkeypatch.setattr(_stp_runs, "read_value", lambda path: {**trained, "seconds": 3.0})
    calls = []
    monkeypatch.setattr(_stp_runs, "evaluate_run", lambda *a, **k: calls.append(a))
    task = sweeps.get_task("maze2d-umaze")
    planner = sweeps.PlannerConfig(ranking="state-value").resolve(task)
    cached = RunPaths(tiny_run).evaluation(planner.label(), trained_step(tiny_run), 3, 7)
    cached.parent.mkdir(parents=True, exist_ok=True)
    same = {"steps": 20, "expectile": 0.5, "trained_steps": 20}
    cached.write_text(json.dumps({"score_mean": 1.0, "starts": "d4rl", "state_value": same}))
    assert _stp_runs.evaluated(tiny_run, planner, 3, 7)["score_mean"] == 1.0
    assert not calls  # ranked by this V: reused
    other = {**same, "trained_steps": 10}  # a V trained to fewer steps made the cached score
    cached.write_text(json.dumps({"score_mean": 1.0, "starts": "d4rl", "state_value": other}))
    _stp_runs.evaluated(tiny_run, planner, 3, 7)
    assert len(calls) == 1
