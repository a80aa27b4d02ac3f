"""Which shortcut-objective settings sample best in few steps? A toy 2-D measurement.

Data: a ring of 8 Gaussians (std 0.1, radius 2). Each sample is a 2-token "plan" whose
token 0 is a fixed dummy state, so the project's own DiT, objective and sampler are used
unchanged. Every variant trains the same steps from the same seed; samples drawn with K
steps are scored by the mean distance to the nearest mode (0.1*sqrt(pi/2) ~ 0.125 is a
perfect sampler) and by the share of the 8 modes that receive at least 5% of samples.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import torch
from _common import save, table

from stp.models.dit import ShortcutDiT
from stp.objectives.config import ShortcutObjectiveConfig
from stp.objectives.shortcut import shortcut_loss, shortcut_targets
from stp.planning.sampler import sample_plans

MODES = torch.tensor(
    [[2 * math.cos(a), 2 * math.sin(a)] for a in torch.arange(8) * 2 * math.pi / 8]
)

VARIANTS = {
    "flow matching only": ShortcutObjectiveConfig(lambda_sc=0.0),
    "loguniform d, 1/4 bootstrap, EMA targets": ShortcutObjectiveConfig(),
    "loguniform d, 1/4 bootstrap, online targets": ShortcutObjectiveConfig(ema_targets=False),
    "loguniform d, 1/8 bootstrap, EMA targets": ShortcutObjectiveConfig(bootstrap_fraction=1 / 8),
    "dyadic d, 1/4 bootstrap, EMA targets": ShortcutObjectiveConfig(step_sampling="dyadic"),
    "dyadic+thirds d, 1/4 bootstrap, EMA": ShortcutObjectiveConfig(step_sampling="dyadic+thirds"),
}


def data(n: int, generator: torch.Generator) -> torch.Tensor:
    modes = MODES[torch.randint(8, (n,), generator=generator)]
    points = modes + 0.1 * torch.randn(n, 2, generator=generator)
    return torch.stack([torch.zeros(n, 2), points], dim=1)  # (n, 2 tokens, 2)


def train(config: ShortcutObjectiveConfig, steps: int, seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    model = ShortcutDiT(obs_dim=2, horizon=2, hidden=64, depth=2, heads=4)
    ema = torch.optim.swa_utils.AveragedModel(
        model, multi_avg_fn=torch.optim.swa_utils.get_ema_multi_avg_fn(0.99)
    )
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(seed)
    target_fn = ema.module if config.ema_targets else model
    for _ in range(steps):
        x_1 = data(256, generator)
        state = x_1[:, 0]
        targets = shortcut_targets(x_1, state, target_fn, config, generator)
        loss, _ = shortcut_loss(
            model(targets.x_t, targets.t, targets.d, state), targets, config.lambda_sc
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        ema.update_parameters(model)
    return ema.module.eval()


def score(model: torch.nn.Module, steps: int, step_conditioned: bool, seed: int) -> tuple:
    generator = torch.Generator().manual_seed(seed + 1000)
    n = 4000
    noise = torch.randn(n, 2, 2, generator=generator)
    samples = sample_plans(
        model, torch.zeros(n, 2), noise, steps, condition_on_step=step_conditioned
    )[:, 1]
    distances = torch.cdist(samples, MODES)  # (n, 8)
    nearest = distances.min(dim=1)
    share = torch.bincount(nearest.indices, minlength=8).float() / n
    return float(nearest.values.mean()), float((share >= 0.05).float().mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seeds", type=int, default=2)
    args = parser.parse_args()
    rows = []
    for name, config in VARIANTS.items():
        tick = time.perf_counter()
        results: dict[int, list[tuple]] = {k: [] for k in (1, 2, 3, 8)}
        for seed in range(args.seeds):
            model = train(dataclasses.replace(config), args.steps, seed)
            for k in results:
                results[k].append(score(model, k, config.lambda_sc > 0, seed))
        row: dict = {"variant": name}
        for k, values in results.items():
            row[f"dist K={k}"] = sum(v[0] for v in values) / len(values)
        row["modes K=1"] = sum(v[1] for v in results[1]) / len(results[1])
        row["train s"] = (time.perf_counter() - tick) / args.seeds
        rows.append(row)
        print(row, flush=True)
    print(table(rows))
    print(f"saved {save('shortcut_design', rows)}")


if __name__ == "__main__":
    main()
