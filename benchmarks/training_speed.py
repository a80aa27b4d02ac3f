"""Training steps/s and peak memory of the cpu and paper presets on maze2d-large windows.

Each preset trains in its own process so its peak resident memory (ru_maxrss) is its own.
`--device cuda` trains on a GPU (and reports its peak allocated memory); `--bf16` adds a
bf16-autocast row beside each float32 one, with both rows' last losses, which is how the
effect of bf16 on speed and loss is measured:

    python benchmarks/training_speed.py --device cuda --bf16 --steps 2000

`--quick --json` times `train_step` alone (cpu preset, batch 64, maze2d-large-shaped
windows of made-up data: the cost does not depend on the values) as the best of several
rounds, beside this machine's matmul rate measured in the same run, and prints one
JSON object in well under a minute.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from _common import matmul_flops, save, table

from stp.models.config import Preset

CHILD = """
import json, resource, sys, time
from pathlib import Path
from stp.runs.config import DataConfig, TrainConfig
import torch
from stp.training.trainer import train
preset, run_dir, device, bf16 = sys.argv[1], sys.argv[5], sys.argv[6], sys.argv[7] == "1"
steps, batch, num_transitions = (int(a) for a in sys.argv[2:5])
# Two log rows: the last one's rate leaves out the first half (start-up, CUDA warm-up).
config = TrainConfig(task="maze2d-large", preset=preset, steps=steps, batch_size=batch,
                     log_every=max(steps // 2, 1), checkpoint_every=10**9,
                     run_dir=Path(run_dir), data=DataConfig(num_transitions=num_transitions))
tick = time.perf_counter()
train(config, progress=False, device=device, bf16=bf16)
seconds = time.perf_counter() - tick
header, *rows = open(Path(run_dir) / "log.csv").read().splitlines()
last = dict(zip(header.split(","), rows[-1].split(",")))
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
result = {"steps_per_s": float(last["steps_per_s"]), "peak_rss_mib": peak, "wall_s": seconds}
if torch.cuda.is_available() and device != "cpu":
    result["peak_cuda_mib"] = torch.cuda.max_memory_allocated() / 2**20
result.update({k: float(last[k]) for k in ("loss_fm", "loss_sc", "loss_critic", "loss_id")})
print(json.dumps(result))
"""


def made_up_training(preset: Preset = "cpu", batch: int = 64, steps: int = 10) -> tuple:
    """(training state, config, `steps` batches) of `preset` on made-up maze2d-large
    windows: the cost of a step does not depend on the values."""
    from stp.data.episodes import Episodes
    from stp.runs.config import DataConfig, TrainConfig, resolve_config
    from stp.tasks import get_task
    from stp.training.distributed import Ranks
    from stp.training.trainer import build, training_windows

    task = get_task("maze2d-large")
    rng = np.random.default_rng(0)
    n = 20_000
    episodes = Episodes.from_flat(
        rng.normal(size=(n, 4)).astype(np.float32),
        rng.normal(size=(n, 2)).astype(np.float32),
        rng.random(n).astype(np.float32),
        np.zeros(n, dtype=bool),
        np.arange(n) % task.episode_length == task.episode_length - 1,
    )
    config = resolve_config(
        TrainConfig(
            task=task.name, preset=preset, batch_size=batch, run_dir=Path("unused"),
            data=DataConfig(),
        )
    )  # fmt: skip
    dataset = training_windows(task, config, episodes)
    state = build(config, task, dataset, None, Ranks(0, 1, torch.device("cpu")))
    batches = [dataset.sample(batch, state.generator) for _ in range(steps)]
    return state, config, batches


def quick_steps_per_s(batch: int = 64, rounds: int = 8, steps: int = 10) -> float:
    """Best-of-`rounds` train_step rate of the cpu preset on made-up maze2d-large windows."""
    from stp.training.trainer import train_step

    state, config, batches = made_up_training("cpu", batch, steps)
    for b in batches:  # warm-up
        train_step(state, b, config)
    best = float("inf")
    for _ in range(rounds):
        tick = time.perf_counter()
        for b in batches:
            train_step(state, b, config)
        best = min(best, (time.perf_counter() - tick) / steps)
    return 1.0 / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--num-transitions", type=int, default=100_000, help="dataset transitions")
    parser.add_argument("--device", default="cpu", help="auto, cpu, cuda, cuda:N or mps")
    parser.add_argument("--bf16", action="store_true", help="add a bf16-autocast row (CUDA)")
    parser.add_argument("--quick", action="store_true", help="train_step of the cpu preset only")
    parser.add_argument("--json", action="store_true", help="print one JSON object (--quick)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: all)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.quick:
        peak = matmul_flops()
        summary = {
            "steps_per_s": quick_steps_per_s(),
            "matmul_gflops": peak / 1e9,
            "preset": "cpu",
            "batch": 64,
            "threads": torch.get_num_threads(),
            "torch": torch.__version__,
        }
        print(json.dumps(summary) if args.json else summary)
        return
    if args.bf16 and not args.device.startswith("cuda"):
        parser.error("--bf16 is offered on CUDA only: pass --device cuda with it")
    rows = []
    precisions = (False, True) if args.bf16 else (False,)
    for preset, batch in (("cpu", 64), ("cpu", 256), ("paper", 64), ("paper", 256)):
        for bf16 in precisions:
            with tempfile.TemporaryDirectory() as tmp:
                out = subprocess.run(
                    [
                        sys.executable,
                        "-c",
                        CHILD,
                        preset,
                        str(args.steps),
                        str(batch),
                        str(args.num_transitions),
                        str(Path(tmp) / "run"),
                        args.device,
                        "1" if bf16 else "0",
                    ],
                    capture_output=True,
                    text=True,
                    check=True,
                )
            result = json.loads(out.stdout.strip().splitlines()[-1])
            precision = "bf16" if bf16 else "fp32"
            rows.append({"preset": preset, "batch": batch, "precision": precision, **result})
    print(table(rows))
    print(f"saved {save('training_speed', rows)}")


if __name__ == "__main__":
    main()
