"""The low-level ant policy that AntMaze data are collected with, trained once per seed.

Stable-Baselines3 SAC on `DirectionFollowingAnt` (envs/ant_direction.py), OGBench's
recipe: reward the torso's velocity along a commanded direction. Why a direction and
not a goal: D4RL's collector rescaled the relative waypoint to norm 10 before its
goal-reaching policy saw it, so what that policy followed was a direction already.
One gradient step per two environment steps (`train_freq=2`) halves SAC's cost on a
CPU core. Every `checkpoint_every` steps the model, its replay buffer and the record
are saved beside the policy (`*.partial.*`), and a killed run continues from there.
"""

from __future__ import annotations

import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from stp.atomic import atomic_write
from stp.data.generate.sac_runs import (
    has_partial,
    learn_resumably,
    load_partial,
    remove_partial,
    save_partial,
    write_record,
)
from stp.envs.ant_direction import DirectionFollowingAnt

if TYPE_CHECKING:
    from stable_baselines3 import SAC


@dataclass
class AntPolicyConfig:
    """How the direction-following ant is trained."""

    # Environment steps (OGBench: 400k). The ant walking BFS waypoints of the cell it is in
    # to the evaluation goal with D4RL's action noise, 30 episodes per maze (medium /
    # large): 90 / 90% after 100k steps, 100 / 97% after 125k; after 150k, 50 episodes:
    # 100 / 90% (with D4RL's own controller, data/generate/antmaze.py: 88 / 86%).
    sac_steps: int = 150_000
    train_freq: int = 2  # environment steps per SAC gradient step
    learning_starts: int = 10_000  # uniformly random steps before SAC updates (RL Zoo value)
    checkpoint_every: int = 25_000  # steps between saves of the unfinished run (resumable)
    eval_episodes: int = 3  # episodes of the mean action per evaluation (at each checkpoint)


@dataclass
class AntPolicyRecord:
    """What the training run produced; saved as JSON beside the policy."""

    seed: int
    sac_steps: int = 0
    # (step, mean velocity along the commanded direction, m/s) of the mean action
    evaluations: list[tuple[int, float]] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)


def ant_policy_path(seed: int, data_dir: Path) -> Path:
    return data_dir / "behaviour" / f"ant-direction-d4rl-sac-seed{seed}.zip"


# Policies trained here with AntPolicyConfig's defaults and shipped with the package
# (seed 0; its record, with the training curve, beside it), so AntMaze data can be
# generated without first spending hours on SAC, and come from the same ant everywhere.
SHIPPED_DIR = Path(__file__).parent / "assets"


def install_shipped_ant_policy(seed: int, policy_path: Path) -> bool:
    """Copy the shipped policy of `seed` (and its record) to `policy_path`; False if none."""
    shipped = SHIPPED_DIR / ant_policy_path(seed, Path()).name
    if not shipped.is_file():
        return False
    policy_path.parent.mkdir(parents=True, exist_ok=True)
    record = shipped.with_suffix(".json")
    if record.is_file():
        atomic_write(policy_path.with_suffix(".json"), lambda tmp: shutil.copyfile(record, tmp))
    atomic_write(policy_path, lambda tmp: shutil.copyfile(shipped, tmp))  # last: "installed"
    return True


def direction_speed(model: SAC, episodes: int, seed: int, length: int = 500) -> float:
    """Mean torso velocity along the commanded direction (m/s) under the mean action."""
    env = DirectionFollowingAnt(episode_length=length)
    speeds = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            speeds.append(info["velocity_along"])
            done = terminated or truncated
    env.close()
    return float(np.mean(speeds))


def train_ant_policy(
    seed: int, policy_path: Path, config: AntPolicyConfig | None = None, progress: bool = True
) -> AntPolicyRecord:
    """Train (or continue training) the direction-following ant; save policy and record."""
    from stable_baselines3 import SAC

    config = config or AntPolicyConfig()
    policy_path.parent.mkdir(parents=True, exist_ok=True)
    env = DirectionFollowingAnt()
    if has_partial(policy_path):
        model, saved = load_partial(policy_path, env)
        record = AntPolicyRecord(**saved)
        if record.evaluations:  # the last evaluation the resumed model had seen
            record.sac_steps = record.evaluations[-1][0]
    else:
        model = SAC(
            "MlpPolicy",
            env,
            learning_starts=config.learning_starts,
            buffer_size=max(config.sac_steps, 1),
            train_freq=config.train_freq,
            seed=seed,
            device="cpu",
            verbose=0,
        )
        record = AntPolicyRecord(seed)
    record.config = asdict(config)

    def evaluate_and_save(step: int, bar: tqdm) -> None:
        speed = direction_speed(model, config.eval_episodes, seed=10_000 * (seed + 1) + step)
        record.evaluations.append((step, speed))
        record.sac_steps = step
        bar.set_postfix(speed=f"{speed:.2f}")
        save_partial(model, policy_path, record)

    learn_resumably(
        model, config.sac_steps, config.checkpoint_every, evaluate_and_save,
        desc="SAC ant", progress=progress,
    )  # fmt: skip
    env.close()
    speed = direction_speed(model, config.eval_episodes, seed=10_000 * (seed + 1))
    record.evaluations.append((model.num_timesteps, speed))
    record.sac_steps = model.num_timesteps
    atomic_write(policy_path, model.save, ".zip")
    write_record(policy_path.with_suffix(".json"), record)
    remove_partial(policy_path)
    return record


def load_ant_policy(policy_path: Path) -> SAC:
    from stable_baselines3 import SAC

    return SAC.load(policy_path, device="cpu")
