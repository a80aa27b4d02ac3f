"""Training steps/s and peak memory of the cpu and paper presets on maze2d-large windows.

Each preset trains in its own process so its peak resident memory (ru_maxrss) is its own.
`--device cuda` trains on a GPU (and reports its peak allocated memory); `--bf16` adds a
bf16-autocast row beside each float32 one, with both rows' last losses, which is how the
effect of bf16 on speed and loss is measured:

    python benchmarks/training_speed.py --device cuda --bf16 --steps 2000
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import save, table

CHILD = """
import json, resource, sys, time
from pathlib import Path
from stp.training.config import DataConfig, TrainConfig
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--num-transitions", type=int, default=100_000, help="dataset transitions")
    parser.add_argument("--device", default="cpu", help="auto, cpu, cuda, cuda:N or mps")
    parser.add_argument("--bf16", action="store_true", help="add a bf16-autocast row (CUDA)")
    args = parser.parse_args()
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
