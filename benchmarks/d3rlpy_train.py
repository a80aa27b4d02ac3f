"""Train d3rlpy's BC, IQL or TD3+BC on a D4RL-layout HDF5 file and export a TorchScript
policy.

Runs in .venv-d3rlpy (benchmarks/setup_d3rlpy.sh), not in the project's venv. The settings
are `_d3rlpy_recipe.baseline_recipe`'s for the algorithm and the file's `--domain` (IQL's
paper's per domain; TD3+BC's paper's; BC d3rlpy's defaults at batch 256); they are written
beside the policy as recipe.json, so a cached policy is only reused under the same recipe.
Batches are drawn as d3rlpy draws them (uniform over transitions) but by one array index
(`ArrayTransitions`): d3rlpy's per-transition Python loop took 40% of BC's step time here.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import d3rlpy
import h5py
import numpy as np
from _d3rlpy_recipe import IQL_SETTINGS, RECIPE_FILE, baseline_recipe


class ArrayTransitions(d3rlpy.dataset.MDPDataset):
    """An MDPDataset whose batches are one fancy index into arrays of all its transitions.

    Its transitions are d3rlpy's (BasicTransitionPicker's): every step of an episode that
    ended in a terminal (next observation and action zero there), all but the last of one
    that timed out. Returns-to-go are not kept: BC, IQL and TD3+BC do not use them.
    """

    def __init__(self, **arrays: np.ndarray):
        super().__init__(**arrays)
        fields = ("observations", "actions", "rewards", "next_observations", "next_actions")
        parts: dict[str, list[np.ndarray]] = {k: [] for k in (*fields, "terminals")}
        for episode in self.episodes:
            n = episode.transition_count
            obs, actions = episode.observations, episode.actions
            next_obs, next_actions = obs[1 : n + 1], actions[1 : n + 1]
            terminals = np.zeros((n, 1), np.float32)
            if episode.terminated:  # d3rlpy's next observation and action there are zero
                next_obs = np.concatenate([next_obs, np.zeros_like(obs[:1])])
                next_actions = np.concatenate([next_actions, np.zeros_like(actions[:1])])
                terminals[-1] = 1.0
            row = (obs[:n], actions[:n], episode.rewards[:n], next_obs, next_actions, terminals)
            for k, part in zip(parts, row, strict=True):
                parts[k].append(part)
        self.arrays = {k: np.concatenate(v).astype(np.float32) for k, v in parts.items()}
        assert len(self.arrays["observations"]) == self.transition_count

    def sample_transition_batch(self, batch_size: int) -> d3rlpy.dataset.TransitionMiniBatch:
        rows = np.random.randint(self.transition_count, size=batch_size)  # d3rlpy.seed's
        return d3rlpy.dataset.TransitionMiniBatch(
            **{k: v[rows] for k, v in self.arrays.items()},
            intervals=np.ones((batch_size, 1), np.float32),
            transitions=[],
        )


def d3rlpy_config(recipe: dict[str, Any]) -> d3rlpy.base.LearnableConfig:
    """The d3rlpy config a recipe names (observations standardised for every algorithm)."""
    scaler = d3rlpy.preprocessing.StandardObservationScaler()
    if recipe["algo"] == "bc":
        return d3rlpy.algos.BCConfig(observation_scaler=scaler, batch_size=recipe["batch_size"])
    if recipe["algo"] == "td3bc":
        settings = {k: v for k, v in recipe.items() if k not in ("algo", "reward_shift")}
        return d3rlpy.algos.TD3PlusBCConfig(observation_scaler=scaler, **settings)
    cosine = recipe["actor_cosine_steps"]
    return d3rlpy.algos.IQLConfig(
        observation_scaler=scaler,
        reward_scaler=(
            None
            if recipe["return_scale"] is None
            else d3rlpy.preprocessing.ReturnBasedRewardScaler(multiplier=recipe["return_scale"])
        ),
        actor_optim_factory=d3rlpy.optimizers.AdamFactory(
            lr_scheduler_factory=(
                None if cosine is None else d3rlpy.optimizers.CosineAnnealingLRFactory(T_max=cosine)
            )
        ),
        batch_size=recipe["batch_size"],
        actor_learning_rate=recipe["actor_learning_rate"],
        critic_learning_rate=recipe["critic_learning_rate"],
        expectile=recipe["expectile"],
        weight_temp=recipe["weight_temp"],
        actor_encoder_factory=d3rlpy.models.VectorEncoderFactory(
            dropout_rate=recipe["actor_dropout"]
        ),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--data", type=Path, required=True, help="D4RL-layout .hdf5 file")
    parser.add_argument("--algo", choices=["bc", "iql", "td3bc"], required=True)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--domain",
        default="locomotion",
        help=f"the file's task domain: IQL's own settings for {', '.join(IQL_SETTINGS)}, "
        "its locomotion ones for any other",
    )
    args = parser.parse_args()
    recipe = baseline_recipe(args.algo, args.domain, args.steps)
    with h5py.File(args.data, "r") as f:
        arrays = {
            k: f[k][()] for k in ("observations", "actions", "rewards", "terminals", "timeouts")
        }
    timeouts = arrays["timeouts"].astype(np.float32)
    timeouts[-1] = 1.0  # d3rlpy drops a trailing episode with neither flag set
    dataset = ArrayTransitions(
        observations=arrays["observations"].astype(np.float32),
        actions=arrays["actions"].astype(np.float32),
        rewards=arrays["rewards"].astype(np.float32) + recipe.get("reward_shift", 0.0),
        terminals=arrays["terminals"].astype(np.float32),
        timeouts=timeouts,
    )
    d3rlpy.seed(args.seed)
    algo = d3rlpy_config(recipe).create(device="cpu:0")
    tick = time.perf_counter()
    algo.fit(
        dataset,
        n_steps=args.steps,
        n_steps_per_epoch=args.steps,
        logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
        show_progress=True,
    )
    seconds = time.perf_counter() - tick
    args.out.mkdir(parents=True, exist_ok=True)
    algo.save_policy(str(args.out / "policy.pt"))
    (args.out / "train_seconds.json").write_text(json.dumps({"seconds": seconds}) + "\n")
    # Last: a folder with a recipe holds a finished policy.
    (args.out / RECIPE_FILE).write_text(json.dumps(recipe, indent=2) + "\n")


if __name__ == "__main__":
    main()
