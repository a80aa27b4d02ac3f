"""Per-action planning latency at C = 30, for K shortcut steps and N environments.

Times `STPPlanner.act` (sampling, critic, feasibility penalty, inverse dynamics) on
maze2d-large's shapes with freshly initialised networks: the cost does not depend on the
weights. Beside each time: the call's matmul FLOPs (torch's FlopCounterMode) and the
floor they set at this machine's fp32 matmul rate, measured in the same run. Times are
the best of several rounds, which discounts other work on a shared machine.

    python benchmarks/planning_latency.py --quick --json   # one JSON object, < 1 minute
    python benchmarks/planning_latency.py                  # the full K x N table
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from _common import matmul_flops, save, table
from torch.utils.flop_counter import FlopCounterMode

from stp.data.windows import Normalizer
from stp.models.config import Preset, model_preset
from stp.models.networks import STPNetworks
from stp.planning.config import PlannerConfig
from stp.planning.planner import STPPlanner
from stp.runs.run_dir import TrainedRun
from stp.tasks import get_task

BOUNDS = (-np.ones(2), np.ones(2))  # maze2d's action box


def make_run(preset: Preset) -> TrainedRun:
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


def time_planner(
    run: TrainedRun, n_env: int, k: int, rounds: int, warm: bool, compile: bool = False
) -> dict:
    """Best-of-`rounds` seconds per `act` call, and the call's matmul FLOPs."""
    config = PlannerConfig(sampling_steps=k, warm_start=warm, compile=compile)
    planner = STPPlanner(run, config, *BOUNDS)
    obs = np.random.default_rng(0).normal(size=(n_env, 4))
    planner.act(obs)  # warm-up (and the previous plan a warm start needs)
    planner.act(obs)  # a warm-started call's shapes compile here under --compile
    with FlopCounterMode(display=False) as counter:
        STPPlanner(run, PlannerConfig(sampling_steps=k, warm_start=warm), *BOUNDS).act(obs)
    calls = max(1, 20 // n_env)
    best = float("inf")
    for _ in range(rounds):
        tick = time.perf_counter()
        for _ in range(calls):
            planner.act(obs)
        best = min(best, (time.perf_counter() - tick) / calls)
    return {"seconds": best, "flops": counter.get_total_flops()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--preset", default="cpu", choices=["cpu", "paper"])
    parser.add_argument("--rounds", type=int, default=10, help="timing rounds (best is kept)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: all)")
    parser.add_argument("--quick", action="store_true", help="N = 1 and 50 at K = 3 only")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--compile", action="store_true", help="torch.compile the DiT")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    run = make_run(args.preset)
    peak = matmul_flops()
    grid = [(1, 3), (50, 3)] if args.quick else [(n, k) for n in (1, 50) for k in (1, 2, 3, 8, 20)]
    rows = []
    for n_env, k in grid:
        # Warm-started calls: what every decision after an episode's first one costs.
        timing = time_planner(run, n_env, k, args.rounds, warm=True, compile=args.compile)
        seconds = timing["seconds"]
        rows.append(
            {
                "preset": args.preset,
                "N_env": n_env,
                "K": k,
                "C": 30,
                "ms_per_call": 1000 * seconds,
                "ms_per_action": 1000 * seconds / n_env,
                "matmul_floor_ms": 1000 * timing["flops"] / peak,
                "fraction_of_matmul_rate": timing["flops"] / seconds / peak,
            }
        )
    by_shape = {(r["N_env"], r["K"]): r for r in rows}
    summary = {
        "decisions_per_s": 1000.0 / by_shape[1, 3]["ms_per_call"],
        "ms_per_action_n1": by_shape[1, 3]["ms_per_action"],
        "ms_per_action_n50": by_shape[50, 3]["ms_per_action"],
        "matmul_floor_ms_n1": by_shape[1, 3]["matmul_floor_ms"],
        "matmul_gflops": peak / 1e9,
        "threads": torch.get_num_threads(),
        "compile": args.compile,
        "preset": args.preset,
        "torch": torch.__version__,
    }
    if args.json:
        print(json.dumps(summary))
        return
    print(f"fp32 matmul (1024^3): {peak / 1e9:.1f} GFLOP/s at {summary['threads']} threads")
    print(table(rows))
    print(f"saved {save(f'planning_latency_{args.preset}', rows, summary=summary)}")


if __name__ == "__main__":
    main()
