"""Training steps/s and peak memory of the cpu and paper presets on maze2d-large windows.

Each preset trains in its own process so its peak resident memory (ru_maxrss) is its own.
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
from stp.training.trainer import train
preset, run_dir = sys.argv[1], sys.argv[5]
steps, batch, num_transitions = (int(a) for a in sys.argv[2:5])
config = TrainConfig(task="maze2d-large", preset=preset, steps=steps, batch_size=batch,
                     log_every=steps, checkpoint_every=10**9, run_dir=Path(run_dir),
                     data=DataConfig(num_transitions=num_transitions))
tick = time.perf_counter()
train(config, progress=False)
seconds = time.perf_counter() - tick
rows = open(Path(run_dir) / "log.csv").read().splitlines()
rate = float(rows[-1].split(",")[-1])
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"steps_per_s": rate, "peak_rss_mib": peak, "wall_s": seconds}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--num-transitions", type=int, default=100_000, help="dataset transitions")
    args = parser.parse_args()
    rows = []
    for preset, batch in (("cpu", 64), ("cpu", 256), ("paper", 64), ("paper", 256)):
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
                ],
                capture_output=True,
                text=True,
                check=True,
            )
        result = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append({"preset": preset, "batch": batch, **result})
    print(table(rows))
    print(f"saved {save('training_speed', rows)}")


if __name__ == "__main__":
    main()
