"""Per-action planning latency and plans/s at C = 30, for K shortcut steps and N envs.

Times `STPPlanner.act` (sampling, critic, feasibility penalty, inverse dynamics) on
maze2d-large's shapes with freshly initialised `cpu`-preset networks: the cost does not
depend on the weights. Also reports achieved FLOP/s of the planner's matmuls against
this machine's fp32 matmul FLOP/s, measured in the same run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import matmul_flops, save, table
from torch.utils.flop_counter import FlopCounterMode

from stp.data.windows import Normalizer
from stp.models.networks import STPNetworks
from stp.planning.planner import PlannerConfig, STPPlanner
from stp.tasks import get_task
from stp.training.config import model_preset
from stp.training.run_dir import TrainedRun


def make_run(preset: str) -> TrainedRun:
    task = get_task("maze2d-large")
    model = model_preset(preset, task.domain)
    networks = STPNetworks(4, 2, task.horizon, model, relative_xy=True).eval()
    mean, std = np.zeros(4, np.float32), np.ones(4, np.float32)
    return TrainedRun(
        task,
        networks,
        Normalizer(mean, std),
        task.horizon,
        task.stride,
        step=0,
        step_conditioned=True,
        min_trained_step=2 / 128,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--preset", default="cpu", choices=["cpu", "paper"])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    run = make_run(args.preset)
    peak = matmul_flops()
    rows = []
    for n_env in (1, 50):
        for k in (1, 2, 3, 4, 8, 20):
            planner = STPPlanner(
                run, PlannerConfig(sampling_steps=k, warm_start=False), -np.ones(2), np.ones(2)
            )
            obs = np.random.default_rng(0).normal(size=(n_env, 4))
            planner.act(obs)  # warm-up
            with FlopCounterMode(display=False) as counter:
                planner.act(obs)
            flops = counter.get_total_flops()
            tick = time.perf_counter()
            for _ in range(args.repeats):
                planner.act(obs)
            seconds = (time.perf_counter() - tick) / args.repeats
            rows.append(
                {
                    "preset": args.preset,
                    "N_env": n_env,
                    "K": k,
                    "C": 30,
                    "ms_per_call": 1000 * seconds,
                    "ms_per_action": 1000 * seconds / n_env,
                    "plans_per_s": n_env * 30 / seconds,
                    "GFLOP_per_s": flops / seconds / 1e9,
                    "fraction_of_matmul_peak": flops / seconds / peak,
                }
            )
    print(f"fp32 matmul (1024^3): {peak / 1e9:.1f} GFLOP/s")
    print(table(rows))
    print(f"saved {save(f'planning_latency_{args.preset}', rows)}")


if __name__ == "__main__":
    main()
