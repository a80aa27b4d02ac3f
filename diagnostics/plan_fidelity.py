"""Do a run's sampled plans move like its data? Positions of plans against the windows they
start from.

Draws windows from the run's own training data, samples plans from noise (K steps, no
warm start) conditioned on each window's first state, and compares the plans' positions
with the windows' (x, y in the mazes, the robot's 9 joint positions in the Kitchen): the
move from s_k at a few tokens, the error against the data at each, and the mean move
per token. A model whose plans follow its data moves about as far as the data does; one
whose positions are not tied to s_k jumps farther.

How precise should the plans be? `data_neighbour_gap` is the data's own spread: how far
apart the moves of two data windows with nearly the same s_k are (each window against
its nearest neighbour by s_k among `--pool` others). With `--samples S` > 1 each window
gets S plans, and `samples_spread` (their mean distance from their mean) and
`samples_mean_error` (the error of that mean) say how much of a plan's error is spread
and how much bias.

    python diagnostics/plan_fidelity.py runs/antmaze/antmaze-medium-play-seed0
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from stp.envs.kitchen import FRANKA_ROBOT_POSITIONS
from stp.planning.sampler import sample_plans
from stp.runs.run_dir import load_run, read_config
from stp.training.trainer import training_episodes, training_windows

ROBOT_JOINTS = FRANKA_ROBOT_POSITIONS.stop  # the Kitchen state's first 9 dims: the arm and hand


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--windows", type=int, default=256)
    parser.add_argument("--steps", type=int, default=None, help="K (default: the task's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--samples", type=int, default=1, help="plans per window")
    parser.add_argument("--pool", type=int, default=20_000, help="windows to find neighbours in")
    args = parser.parse_args()
    run, config = load_run(args.run_dir), read_config(args.run_dir)
    task = run.task
    episodes, id_episodes = training_episodes(task, config.data)
    dataset = training_windows(
        task,
        config,
        episodes,
        normalizer=run.normalizer,
        id_episodes=id_episodes,
        plan_coordinates=run.plan_coordinates,
    )
    generator = torch.Generator().manual_seed(args.seed)
    windows = dataset.sample(args.windows, generator).windows  # normalised (B, H, D)
    pool = dataset.sample(args.pool, generator).windows
    with torch.inference_mode():
        noise = torch.randn((len(windows) * args.samples, *windows.shape[1:]), generator=generator)
        plans = sample_plans(
            run.networks.sampling_model,
            windows[:, 0],  # each window's state for its S consecutive plans
            noise,
            args.steps or task.sampling_steps,
            0.0,
            run.step_conditioned,
            min_trained_step=run.min_trained_step,
        )
        plans = run.plan_coordinates.from_flow(plans)
    dims = ROBOT_JOINTS if task.domain == "kitchen" else 2  # the state's leading positions
    data_xy = run.normalizer.unnormalize(windows)[..., :dims].numpy()
    plan_xy = run.normalizer.unnormalize(plans)[..., :dims].numpy()
    plan_xy = plan_xy.reshape(len(windows), args.samples, *plan_xy.shape[1:])  # (B, S, H, P)
    pool_xy = run.normalizer.unnormalize(pool)[..., :dims].numpy()
    distance = torch.cdist(windows[:, 0], pool[:, 0])
    distance[distance < 1e-6] = torch.inf  # the window itself, drawn into the pool again
    neighbour = distance.argmin(dim=1).numpy()
    neighbour_xy = pool_xy[neighbour]
    rows = []
    for k in sorted({1, 2, 5, 10, run.horizon // 2, run.horizon - 1}):
        move, plan_k = data_xy[:, k] - data_xy[:, 0], plan_xy[:, :, k]
        row = {
            "token": k,
            "data_move": float(np.linalg.norm(move, axis=-1).mean()),
            "data_neighbour_gap": float(
                np.linalg.norm(move - (neighbour_xy[:, k] - neighbour_xy[:, 0]), axis=-1).mean()
            ),
            "plan_move": float(np.linalg.norm(plan_k - plan_xy[:, :, 0], axis=-1).mean()),
            "plan_error": float(np.linalg.norm(plan_k - data_xy[:, None, k], axis=-1).mean()),
        }
        if args.samples > 1:
            mean = plan_k.mean(axis=1)
            row["samples_spread"] = float(np.linalg.norm(plan_k - mean[:, None], axis=-1).mean())
            row["samples_mean_error"] = float(np.linalg.norm(mean - data_xy[:, k], axis=-1).mean())
        rows.append(row)
    plan_xy = plan_xy[:, 0]  # one plan per window for the per-token move
    per_token = {
        "data": float(np.linalg.norm(np.diff(data_xy, axis=1), axis=-1).mean()),
        "plans": float(np.linalg.norm(np.diff(plan_xy, axis=1), axis=-1).mean()),
    }
    start_gap = np.linalg.norm(data_xy[:, 0] - neighbour_xy[:, 0], axis=-1).mean()
    print(json.dumps({"run": str(args.run_dir), "step": run.step, "position_dims": dims,
                      "samples": args.samples, "neighbour_start_gap": float(start_gap),
                      "tokens": rows, "mean_move_per_token": per_token}, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
