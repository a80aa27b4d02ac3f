"""d3rlpy's BC, IQL and TD3+BC as baselines: trained in .venv-d3rlpy, rolled out by our loop.

d3rlpy pins gymnasium 1.0.0, which gymnasium-robotics refuses, so training runs in its
own venv (`bash benchmarks/setup_d3rlpy.sh`) by `d3rlpy_train.py`, which exports a
TorchScript policy; evaluation loads that policy here, under the project's protocol.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from _d3rlpy_recipe import baseline_recipe, check_recipe
from _data_stamp import check_data_file, stamp_data_file

from stp.data.d4rl import write_d4rl
from stp.data.generation import generated_file
from stp.data.sources import load_task_episodes
from stp.envs.rollout import rollout
from stp.evaluation.scores import ScoreSummary, summarize
from stp.tasks import get_task

D3RLPY_PYTHON = Path(".venv-d3rlpy/bin/python")
ALGOS = ("bc", "iql", "td3bc")


@dataclass
class PolicyStep:
    actions: np.ndarray  # (N, act_dim)


class TorchScriptPolicy:
    """A d3rlpy policy exported by save_policy (preprocessing included)."""

    def __init__(self, path: Path, low: np.ndarray, high: np.ndarray):
        self.module = torch.jit.load(str(path))
        self.low, self.high = low, high

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> PolicyStep:
        with torch.inference_mode():
            actions = self.module(torch.as_tensor(observations, dtype=torch.float32)).numpy()
        return PolicyStep(np.clip(actions, self.low, self.high))


@dataclass
class BaselineResult:
    summary: ScoreSummary
    train_seconds: float  # d3rlpy's fit() wall time (data loading excluded)
    seconds_per_action: float  # policy time per environment step during evaluation


def baseline_dir(task_name: str, algo: str, steps: int, seed: int, root: Path) -> Path:
    """Where one baseline's exported policy (and anything cached beside it) lives."""
    return root / f"{task_name}-d3rlpy-{algo}-{steps}steps-seed{seed}"


def check_cached_baseline(out: Path, task_name: str, algo: str, steps: int) -> None:
    """Refuse the cached policy (and its evaluations) in `out` unless it was trained with
    the current recipe for the task's domain."""
    check_recipe(out, baseline_recipe(algo, get_task(task_name).domain, steps))


def trained_policy(task_name: str, algo: str, steps: int, seed: int, root: Path) -> Path:
    """Train `algo` on the task's generated data unless already done; returns its dir.

    A policy already there is reused only if it was trained with the current recipe
    (`check_cached_baseline`) and, where it is stamped, on the file now on disk
    (`check_data_file`). d3rlpy reads the episodes stp's own loader yields (the file's
    episodes, the Kitchen's 30-dim state), written in D4RL's layout beside the policy and
    deleted once d3rlpy exits, so a baseline learns from exactly the states its evaluation
    observes.
    """
    if not D3RLPY_PYTHON.exists():
        raise FileNotFoundError(
            f"{D3RLPY_PYTHON} not found; run `bash benchmarks/setup_d3rlpy.sh` first"
        )
    task = get_task(task_name)
    out = baseline_dir(task.name, algo, steps, seed, root)
    _, source = generated_file(task, None, 0, None)  # the file baseline_training_file reads
    if (out / "policy.pt").exists():
        check_cached_baseline(out, task_name, algo, steps)
        if source.is_file():
            check_data_file(out, source)
    else:
        data = baseline_training_file(task_name, out)
        if source.is_file():
            stamp_data_file(out, source)
        command = [str(D3RLPY_PYTHON), "benchmarks/d3rlpy_train.py", "--data", str(data)]
        command += ["--algo", algo, "--steps", str(steps), "--seed", str(seed)]
        command += ["--domain", task.domain]
        try:
            subprocess.run([*command, "--out", str(out)], check=True)
        finally:
            data.unlink(missing_ok=True)  # ~100 MB on AntMaze; rewritten on the next try
    return out


def baseline_training_file(task_name: str, out: Path, source: str = "generated") -> Path:
    """The task's episodes from `source`, as stp loads them, in D4RL's layout under `out`."""
    episodes = load_task_episodes(get_task(task_name), source, maze_paths="arrivals")
    return write_d4rl(out / "data.hdf5", episodes.to_d4rl_arrays(), {"task": task_name})


def evaluate_baseline(
    task_name: str,
    algo: str,
    steps: int,
    seed: int,
    episodes: int,
    root: Path,
    episode_seed: int = 0,
) -> BaselineResult:
    """Train (if needed) and roll out one baseline on episode seeds episode_seed.. ."""
    task = get_task(task_name)
    out = trained_policy(task_name, algo, steps, seed, root)
    parallel = min(50, episodes)
    result = rollout(
        task.make_env,
        task.episode_length,
        lambda _, space: TorchScriptPolicy(out / "policy.pt", space.low, space.high),
        episodes,
        seed=episode_seed,
        parallel=parallel,
        progress=False,
    )
    return BaselineResult(
        summarize(task, result.rewards, result.successes),
        json.loads((out / "train_seconds.json").read_text())["seconds"],
        result.policy_seconds / max(result.policy_actions, 1),
    )
