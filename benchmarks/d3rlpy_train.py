"""Train d3rlpy's BC, IQL or TD3+BC on a D4RL-layout HDF5 file and export a TorchScript
policy.

Runs in .venv-d3rlpy (benchmarks/setup_d3rlpy.sh), not in the project's venv. BC takes
d3rlpy's defaults; IQL takes its paper's settings for the file's `--domain` (batch 256,
lr 3e-4; locomotion and Maze2D: expectile 0.7, temperature 3; AntMaze: reward - 1,
expectile 0.9, temperature 10; Kitchen and Adroit: expectile 0.7, temperature 0.5,
dropout 0.1 in the actor; on locomotion files, as IQL's code does for hopper, walker2d and
halfcheetah, rewards scaled by 1000 / the file's range of episode returns and the actor's
rate cosine-decayed to 0 over --steps; elsewhere the actor's rate is constant); TD3+BC
d3rlpy's defaults, which are its paper's (alpha 2.5, batch 256, lr 3e-4, policy noise 0.2
clipped at 0.5, actor every 2nd step). All three standardise observations.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import d3rlpy
import h5py
import numpy as np

# IQL's per-domain (expectile, temperature, actor dropout), from its paper's appendix;
# every other domain takes its locomotion settings.
IQL_LOCOMOTION: tuple[float, float, float | None] = (0.7, 3.0, None)
IQL_SETTINGS: dict[str, tuple[float, float, float | None]] = {
    "antmaze": (0.9, 10.0, None),
    "kitchen": (0.7, 0.5, 0.1),
    "adroit": (0.7, 0.5, 0.1),
}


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
    with h5py.File(args.data, "r") as f:
        arrays = {
            k: f[k][()] for k in ("observations", "actions", "rewards", "terminals", "timeouts")
        }
    timeouts = arrays["timeouts"].astype(np.float32)
    timeouts[-1] = 1.0  # d3rlpy drops a trailing episode with neither flag set
    dataset = d3rlpy.dataset.MDPDataset(
        observations=arrays["observations"].astype(np.float32),
        actions=arrays["actions"].astype(np.float32),
        rewards=arrays["rewards"].astype(np.float32) - (1.0 if args.domain == "antmaze" else 0.0),
        terminals=arrays["terminals"].astype(np.float32),
        timeouts=timeouts,
    )
    d3rlpy.seed(args.seed)
    scaler = d3rlpy.preprocessing.StandardObservationScaler()
    if args.algo == "iql":
        expectile, weight_temp, actor_dropout = IQL_SETTINGS.get(args.domain, IQL_LOCOMOTION)
        locomotion = args.domain == "locomotion"
        config = d3rlpy.algos.IQLConfig(
            observation_scaler=scaler,
            # temperature 3 is set for returns spanning 1000
            reward_scaler=(
                d3rlpy.preprocessing.ReturnBasedRewardScaler(multiplier=1000.0)
                if locomotion
                else None
            ),
            actor_optim_factory=d3rlpy.optimizers.AdamFactory(
                lr_scheduler_factory=(
                    d3rlpy.optimizers.CosineAnnealingLRFactory(T_max=args.steps)
                    if locomotion
                    else None
                )
            ),
            batch_size=256,
            actor_learning_rate=3e-4,
            critic_learning_rate=3e-4,
            expectile=expectile,
            weight_temp=weight_temp,
            actor_encoder_factory=d3rlpy.models.VectorEncoderFactory(dropout_rate=actor_dropout),
        )
    elif args.algo == "td3bc":
        config = d3rlpy.algos.TD3PlusBCConfig(observation_scaler=scaler)
    else:
        config = d3rlpy.algos.BCConfig(observation_scaler=scaler, batch_size=256)
    algo = config.create(device="cpu:0")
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


if __name__ == "__main__":
    main()
