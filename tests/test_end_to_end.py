"""Tiny data -> training -> evaluation, through the same functions the CLI calls."""

from __future__ import annotations

import dataclasses
import json
import runpy
from pathlib import Path

import h5py
import numpy as np

from stp.cli import main
from stp.evaluation.evaluate import evaluate_run
from stp.planning.config import PlannerConfig
from stp.runs.config import DataConfig, TrainConfig
from stp.runs.run_dir import read_config
from stp.training.trainer import train

REPO = Path(__file__).resolve().parents[1]


def test_train_then_evaluate_is_reproducible(tiny_run: Path):
    run_dir = tiny_run
    planner = PlannerConfig(candidates=4)
    first, out = evaluate_run(run_dir, planner, episodes=3, parallel=2, progress=False)
    saved = json.loads(out.read_text())
    assert out.name == "K3-C4-warm-fea5-step30-n3-seed0.json"  # tiny_config trains 30 steps
    assert saved["episodes"] == 3 and len(saved["returns"]) == 3
    assert saved["protocol"].startswith("d4rl") and saved["sticky_protocol"].startswith("sticky")
    assert saved["sticky_score_mean"] >= saved["score_mean"]  # the lenient protocol
    assert 0.0 <= saved["no_feasible_candidate_share"] <= 1.0
    assert saved["torch_threads"] == 1  # tests compute on one thread (conftest.py)
    assert out.with_suffix(".png").is_file()
    second, _ = evaluate_run(run_dir, planner, episodes=3, parallel=2, progress=False)
    assert first == second
    # A score is the D4RL normalisation of the plain return.
    returns = np.array(saved["returns"])
    expected = 100 * (returns - 23.85) / (161.86 - 23.85)
    assert np.isclose(first.score_mean, expected.mean())


def test_a_run_trained_further_keeps_the_evaluation_of_its_earlier_checkpoint(tiny_run: Path):
    from stp.training.trainer import resume_training

    planner = PlannerConfig(candidates=2, sampling_steps=1)
    _, early = evaluate_run(tiny_run, planner, episodes=1, parallel=1, progress=False, plot=False)
    resume_training(tiny_run, steps=32, progress=False)
    _, late = evaluate_run(tiny_run, planner, episodes=1, parallel=1, progress=False, plot=False)
    assert (early.name, late.name) == ("K1-C2-warm-fea5-step30-n1-seed0.json",
                                       "K1-C2-warm-fea5-step32-n1-seed0.json")  # fmt: skip
    assert json.loads(early.read_text())["train_step"] == 30
    assert json.loads(late.read_text())["train_step"] == 32


def test_evaluation_does_not_depend_on_how_episodes_are_batched(tiny_run: Path, monkeypatch):
    import stp.evaluation.evaluate as evaluate_module

    run_dir = tiny_run
    drawn: list[list[np.ndarray]] = []
    monkeypatch.setattr(
        evaluate_module, "plot_rollouts", lambda layout, paths, *rest: drawn.append(paths)
    )
    returns = []
    for parallel in (1, 3):
        _, out = evaluate_run(
            run_dir, PlannerConfig(candidates=3), episodes=3, parallel=parallel, progress=False
        )
        returns.append(json.loads(out.read_text())["returns"])
    assert returns[0] == returns[1]
    assert len(drawn) == 2 and len(drawn[0]) == 3
    # Not bit for bit: float32 matmuls over 1 and 3 environments' plans round differently
    # (1e-10 in positions, up to 1e-6 in velocities here), so paths agree to rounding.
    for one, three in zip(*drawn, strict=True):
        np.testing.assert_allclose(one, three, rtol=0, atol=1e-5)


def test_cli_train_and_evaluate(tiny_config: TrainConfig, capsys):
    # Model sizes are not CLI flags; the cpu preset at H=4 keeps this fast enough.
    run_dir = tiny_config.run_dir
    main([
        "train", "maze2d-umaze", "--steps", "3", "--batch-size", "8", "--horizon", "4",
        "--stride", "5", "--run-dir", str(run_dir),
        "--data.num-transitions", str(tiny_config.data.num_transitions),
        "--data.data-dir", str(tiny_config.data.data_dir),
    ])  # fmt: skip
    main([
        "evaluate", str(run_dir), "--episodes", "1", "--candidates", "2",
        "--sampling-steps", "1", "--no-warm-start", "--no-feasibility", "--no-plot",
    ])  # fmt: skip
    out = capsys.readouterr().out
    assert "K1-C2-nowarm-nofea" in out and "maze2d-umaze" in out


def test_locomotion_train_then_evaluate(tiny_hopper, tiny_config: TrainConfig, monkeypatch, capsys):
    """hopper-medium end to end: H = 4, M = 1 from the registry, no feasibility term; ranked
    by V(s) and by Q(s, a) after `stp train-value`; then the inverse dynamics diagnostic
    follows the data."""
    config = dataclasses.replace(
        tiny_config,
        task="hopper-medium",
        horizon=None,
        stride=None,
        data=DataConfig(num_transitions=tiny_hopper.medium_steps, data_dir=tiny_hopper.root),
    )
    run_dir = train(config, progress=False)
    saved = read_config(run_dir)
    assert (saved.horizon, saved.stride, saved.discount) == (4, 1, 0.997)
    summary, out = evaluate_run(
        run_dir, PlannerConfig(candidates=4), episodes=2, parallel=2, progress=False
    )
    assert out.name == "K3-C4-warm-shift-top10-fea5-step30-n2-seed0.json"  # M = 1: shifted
    assert summary.success_rate is None  # locomotion has no success notion
    assert not out.with_suffix(".png").exists()  # pictures are drawn for mazes only
    returns = np.array(json.loads(out.read_text())["returns"])
    assert np.isclose(summary.score_mean, (100 * (returns + 20.272305) / 3254.572305).mean())
    # The same run ranked by a TD-learnt V(s), trained by the CLI (hopper's falls included).
    main(["train-value", str(run_dir), "--steps", "20", "--batch-size", "8", "--hidden", "16"])
    assert "state value:" in capsys.readouterr().out
    planner = PlannerConfig(candidates=4, ranking="state-value")
    _, out = evaluate_run(run_dir, planner, episodes=2, parallel=2, progress=False)
    assert out.name == "K3-C4-warm-shift-top10-sv-fea5-step30-n2-seed0.json"
    # ... and by IQL's Q of each plan's first action (hopper's 3-dim actions).
    args = ["train-value", str(run_dir), "--kind", "action", "--steps", "20", "--hidden", "16"]
    main(args)
    assert "action value:" in capsys.readouterr().out
    planner = PlannerConfig(candidates=4, ranking="action-value")
    _, out = evaluate_run(run_dir, planner, episodes=2, parallel=2, progress=False)
    assert out.name == "K3-C4-warm-shift-top10-qv-fea5-step30-n2-seed0.json"
    assert json.loads(out.read_text())["action_value"]["kind"] == "action"

    # diagnostics/inverse_dynamics.py from data states: replaying the data's actions earns
    # the data's rewards and ends on its states (the simulator restarts where the data was).
    capsys.readouterr()
    monkeypatch.setenv("STP_DATA_DIR", str(tiny_hopper.root))  # where the SAC policy is
    args = ["--starts", "3", "--follow", "4", "--behaviour", "--episodes", "1"]
    monkeypatch.setattr("sys.argv", ["inverse_dynamics", str(run_dir), *args])
    runpy.run_path(str(REPO / "diagnostics" / "inverse_dynamics.py"), run_name="__main__")
    printed = capsys.readouterr().out
    report = json.loads(printed[printed.index("{") :])
    followed = report["followed"]
    run_h = f"run's inverse dynamics (step {config.steps})"
    assert set(followed) == {"zero actions", "data's own actions", run_h}
    replay = followed["data's own actions"]
    assert replay["fell"] == 0.0 and replay["state_error"] < 0.01  # float32 data: not 0
    assert replay["state_error"] < 0.1 * followed["zero actions"]["state_error"]
    assert np.isclose(replay["reward_per_step"], report["data_reward_per_step"], atol=1e-3)
    assert all(0.0 <= f["fell"] <= 1.0 and f["state_error"] >= 0.0 for f in followed.values())
    # --behaviour: whole episodes of the SAC policy, and of h steered to its next states
    (scores,) = report["behaviour_subgoals"].values()
    assert set(scores) == {"behaviour policy", "h to the behaviour's next state"}
    assert all(np.isfinite(v) for v in scores.values())


def test_antmaze_train_then_evaluate(tmp_path, tiny_config: TrainConfig, monkeypatch, capsys):
    """antmaze-medium-diverse end to end on a tiny generated file: D4RL's 0 / 1 score;
    then the diagnostics take the run apart."""
    from stp.data.generate.ant_policy import AntPolicyConfig, ant_policy_path, train_ant_policy
    from stp.data.generation import generate_dataset
    from stp.tasks import get_task
    from stp.training.trainer import training_episodes

    root = tmp_path / "data"
    sac = AntPolicyConfig(sac_steps=200, learning_starts=100, checkpoint_every=1000)
    train_ant_policy(0, ant_policy_path(0, root), sac, progress=False)
    task = get_task("antmaze-medium-diverse")
    file = generate_dataset(task, 4000, 0, root, progress=False)  # 250 steps per env
    # The barely trained ant reaches the goal only by chance: mark an arrival at step 245 of the
    # first episode, so the default goal paths hold one path a plan fits in.
    with h5py.File(file, "r+") as h5:
        h5["rewards"][245], h5["terminals"][245] = 1.0, True
    config = dataclasses.replace(
        tiny_config,
        task=task.name,
        steps=10,
        horizon=None,
        stride=None,
        data=DataConfig(num_transitions=4000, data_dir=root),
    )
    plans, steps = training_episodes(task, config.data)
    assert plans.lengths[0] == 246 and plans.num_transitions < steps.num_transitions == 4000
    run_dir = train(config, progress=False)
    saved = read_config(run_dir)
    assert (saved.horizon, saved.stride, saved.discount) == (40, 25, 0.997)
    summary, out = evaluate_run(
        run_dir, PlannerConfig(candidates=2), episodes=1, parallel=1, progress=False
    )
    assert out.name == "K2-C2-warm-fea5prefix-step10-n1-seed0.json"  # AntMaze: prefix rule
    assert summary.success_rate is not None
    assert summary.score_mean == 100.0 * summary.success_rate
    assert out.with_suffix(".png").is_file()

    monkeypatch.setenv("STP_DATA_DIR", str(root))  # where the diagnostics find the ant
    copy = tmp_path / "copy"
    reports = {}
    for script, args in [
        ("inverse_dynamics", ["--behaviour", "--starts", "2", "--follow", "2", "--min-move",
                              "0", "--train-steps", "3", "--batch-size", "4",
                              "--save-into", str(copy)]),
        ("plan_execution", ["--episodes", "1", "--episode-length", "50"]),
        ("plan_fidelity", ["--windows", "4"]),
    ]:  # fmt: skip
        monkeypatch.setattr("sys.argv", [script, str(run_dir), *args])
        runpy.run_path(str(REPO / "diagnostics" / f"{script}.py"), run_name="__main__")
        printed = capsys.readouterr().out
        reports[script] = json.loads(printed[printed.index("{") :])
    assert set(reports["inverse_dynamics"]["xy_error_after_follow"]) >= {"behaviour ant"}
    assert (copy / "checkpoints" / "last.pt").is_file() and (copy / "config.json").is_file()
    assert reports["plan_execution"]["executor"] == "behaviour"
    assert 0.0 <= reports["plan_execution"]["success_rate"] <= 1.0


def test_the_diagnostics_take_a_kitchen_run_apart(user_data, tmp_path, monkeypatch, capsys):
    """On a Kitchen run, diagnostics/inverse_dynamics.py plays the data's episodes from the
    reset and counts the targets each way of acting completes; plan_fidelity.py compares
    the robot's joint positions."""
    run_dir = tmp_path / "run"
    main(["train", "kitchen-partial", "--steps", "2", "--batch-size", "4", "--run-dir",
          str(run_dir), "--data.path", str(user_data.d4rl_file("kitchen-partial"))])  # fmt: skip
    capsys.readouterr()
    args = ["--starts", "2", "--train-steps", "2", "--batch-size", "4"]
    monkeypatch.setattr("sys.argv", ["inverse_dynamics", str(run_dir), *args])
    runpy.run_path(str(REPO / "diagnostics" / "inverse_dynamics.py"), run_name="__main__")
    printed = capsys.readouterr().out
    report = json.loads(printed[printed.index("{") :])
    completed = report["targets_completed"]
    assert set(completed) == {
        "zero actions",
        "data's own actions",
        "run's inverse dynamics (step 2)",
        "fresh (2 x 4, lr 0.001, state)",
    }
    assert all(0.0 <= v <= 4.0 for v in completed.values())
    assert "xy_error_after_follow" not in report
    reach = report["subgoal_reach"]  # replaying the data's actions lands on its own states
    assert reach["data's own actions"]["reach_error"] < 0.1 < reach["zero actions"]["reach_error"]

    args = ["--episodes", "1", "--episode-length", "12"]
    monkeypatch.setattr("sys.argv", ["plan_tracking", str(run_dir), *args])
    runpy.run_path(str(REPO / "diagnostics" / "plan_tracking.py"), run_name="__main__")
    printed = capsys.readouterr().out
    tracked = json.loads(printed[printed.index("{") :])
    assert (tracked["position_dims"], tracked["stride"], len(tracked["scores"])) == (9, 4, 1)
    assert min(tracked[k] for k in ("reach_error", "executed_move", "plan_drift")) >= 0.0

    args = ["--windows", "4", "--samples", "3", "--pool", "16"]
    monkeypatch.setattr("sys.argv", ["plan_fidelity", str(run_dir), *args])
    runpy.run_path(str(REPO / "diagnostics" / "plan_fidelity.py"), run_name="__main__")
    printed = capsys.readouterr().out
    fidelity = json.loads(printed[printed.index("{") :])
    assert fidelity["position_dims"] == 9  # the arm's 7 joints and the hand's 2
    assert all(row["data_move"] >= 0.0 for row in fidelity["tokens"])
    for row in fidelity["tokens"]:  # the mean of 3 plans is no farther than the 3 on average
        assert row["samples_mean_error"] <= row["plan_error"] + 1e-6
        assert row["data_neighbour_gap"] >= 0.0 and row["samples_spread"] >= 0.0


def test_plan_tracking_measures_reach_and_drift_against_the_states_reached():
    tracking = runpy.run_path(str(REPO / "diagnostics" / "plan_tracking.py"))["tracking"]
    states = np.arange(9.0)[:, None] * np.array([[1.0, 0.0]])  # x moves 1 per step
    stride, horizon = 2, 3
    faithful = np.stack([states[t : t + stride * horizon : stride] for t in range(4)])
    measured = tracking(states[:5], faithful, stride)
    assert measured["reach_error"] == [0.0, 0.0] and measured["plan_drift"] == [0.0, 0.0]
    assert measured["executed_move"] == [2.0, 2.0]
    wandering = faithful.copy()
    wandering[:, 1:, 1] = np.arange(4.0)[:, None]  # each plan's subgoals 1 higher in y
    measured = tracking(states[:5], wandering, stride)
    assert measured["reach_error"] == [0.0, 1.0]  # plan t's first subgoal sits at y = t
    assert measured["plan_drift"] == [2.0, 2.0]  # plan t + 2 lifts them by 2
