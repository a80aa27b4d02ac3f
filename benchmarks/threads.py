"""Training and planning speed at 1 and 2 torch threads, both presets, in one run.

Each (preset, threads) pair runs in its own process started with OMP_NUM_THREADS set, so
the OpenMP pool is the size torch uses. Training is `train_step` on made-up
maze2d-large windows (batch 64); planning is one `STPPlanner.act` for 50 environments at
K = 3, C = 30 (the evaluation default). Both are reported as the median of several
rounds, which keeps a collapse under stolen CPU time visible, and as the best round.
Run it on an otherwise idle machine; `--load N` keeps N spinning processes running
beside the measurement, which is how other work (or a host stealing CPU time) looks to
torch's threads:

    python benchmarks/threads.py --record            # table; records into results/speed.json
    python benchmarks/threads.py --record --load 2   # the same with both cores busy
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
from _common import save, table

HERE = Path(__file__).resolve().parent
THREADS = (1, 2)
PRESETS = ("cpu", "paper")


def train_rates(preset: str, rounds: int, steps: int) -> list[float]:
    """Steps/s of `rounds` rounds of `steps` train_steps each (after one warm-up round)."""
    from training_speed import made_up_training

    state, config, batches = made_up_training(preset, batch=64, steps=steps)
    from stp.training.trainer import train_step

    rates = []
    for round_ in range(rounds + 1):
        tick = time.perf_counter()
        for batch in batches:
            train_step(state, batch, config)
        if round_:  # the first round warms up
            rates.append(steps / (time.perf_counter() - tick))
    return rates


def plan_seconds(preset: str, rounds: int, environments: int = 50) -> list[float]:
    """Seconds per planner call for `environments` observations, per round."""
    from planning_latency import BOUNDS, make_run

    from stp.planning.config import PlannerConfig
    from stp.planning.planner import STPPlanner

    planner = STPPlanner(make_run(preset), PlannerConfig(sampling_steps=3), *BOUNDS)
    obs = np.random.default_rng(0).normal(size=(environments, 4))
    planner.act(obs)
    planner.act(obs)  # warm-up, and a previous plan for the warm start
    seconds = []
    for _ in range(rounds):
        tick = time.perf_counter()
        planner.act(obs)
        seconds.append(time.perf_counter() - tick)
    return seconds


def child(preset: str, threads: int) -> None:
    torch.set_num_threads(threads)
    rounds, steps = (8, 10) if preset == "cpu" else (4, 3)
    result = {
        "train": train_rates(preset, rounds, steps),
        "plan": plan_seconds(preset, rounds=8 if preset == "cpu" else 4),
        "threads": torch.get_num_threads(),
    }
    print(json.dumps(result))


def measure(preset: str, threads: int) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    out = subprocess.run(
        [sys.executable, __file__, "--child", preset, str(threads)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
        cwd=HERE,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--child", nargs=2, metavar=("PRESET", "THREADS"), help=argparse.SUPPRESS)
    parser.add_argument("--record", action="store_true", help="merge into results/speed.json")
    parser.add_argument("--load", type=int, default=0, help="spinning processes beside it")
    args = parser.parse_args()
    if args.child:
        child(args.child[0], int(args.child[1]))
        return
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    try:
        measure_all(args.record, args.load)
    finally:
        for hog in hogs:
            hog.kill()


def measure_all(save_records: bool, load: int) -> None:
    beside = f", {load} spinning processes beside it" if load else ", idle machine"
    command = "python benchmarks/threads.py --record" + (f" --load {load}" if load else "")
    rows, records = [], []
    today = time.strftime("%Y-%m-%d", time.gmtime())
    for preset in PRESETS:
        for threads in THREADS:
            result = measure(preset, threads)
            train, plan = result["train"], result["plan"]
            rows.append({
                "preset": preset, "threads": threads,
                "train steps/s (median)": statistics.median(train), "(best)": max(train),
                "plan ms (median)": 1000 * statistics.median(plan), "(best) ": 1000 * min(plan),
            })  # fmt: skip
            print(rows[-1], flush=True)
            for what, setting, value, unit in (
                ("training steps per second (median of rounds)",
                 f"{preset} preset, batch 64, maze2d-large shapes{beside}",
                 statistics.median(train), "1/s"),
                ("planner call (median of rounds)",
                 f"{preset} preset, 50 environments, C = 30, K = 3, maze2d-large shapes{beside}",
                 1000 * statistics.median(plan), "ms"),
            ):  # fmt: skip
                records.append({
                    "benchmark": "threads", "measure": what, "setting": setting,
                    "value": round(value, 2), "unit": unit, "threads": threads,
                    "compile": False, "date": today, "command": command,
                })  # fmt: skip
    print(table(rows))
    save(f"threads-load{load}", rows)
    if save_records:
        record(records)


def record(records: list[dict]) -> None:
    """Merge into results/speed.json, replacing earlier records of the same settings."""
    path = HERE / "results" / "speed.json"
    same = {(r["setting"], r["threads"], r["measure"]) for r in records}
    kept = [
        r
        for r in json.loads(path.read_text())
        if r.get("benchmark") != "threads" or (r["setting"], r["threads"], r["measure"]) not in same
    ]
    path.write_text(json.dumps(kept + records, indent=2, ensure_ascii=False) + "\n")


if __name__ == "__main__":
    main()
