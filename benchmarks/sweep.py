"""Tasks over training seeds: STP's defaults, its ablations, baselines and references.

For every task x training seed, STP is trained once with the task's defaults (cached under
--root as `<task>-seed<S>`); a variant that trains differently gets its own run,
`<task>-<name>-seed<S>` (`stp-arrivals`: trained on the controller's
arrival-to-arrival episodes with the sparse critic target; `stp-position-weight-10`: x, y
weighted 10 : 1 in the shortcut loss; `stp-position-weight-1`: the paper's plain MSE,
AntMaze's cpu-preset default being 30 : 1; `stp-id256`: the inverse dynamics on 256
tuples per step at lr 1e-3, AntMaze's and Kitchen's default; `stp-id64`: on the planner's 64 windows
per step at its lr 3e-4, the other domains' default; `stp-return-weight-2`: each plan's
shortcut loss weighted exp(2 (R - 1)) by its scaled return R, Diffusion Veteran's
locomotion planner; `stp-timeout-tail`: the critic's return continued past a timed-out
episode at its mean reward, `--timeout-tail mean`, locomotion's default;
`stp-no-timeout-tail`: stopped there, `--timeout-tail none`). A training variant joins a planner
variant by name: `stp-id64-no-warm-start` is the `stp-id64` run played without warm
start. Then each planner variant is evaluated on episode
seeds --episode-seed .. + episodes - 1 (cached in the run's eval/ folder). The variants
`bc`, `iql` and `td3bc` are d3rlpy's BC, IQL and TD3+BC (IQL with its paper's settings per
domain, see benchmarks/_d3rlpy_recipe.py), each trained for --baseline-steps on the same file with
the same training seed and rolled out on the same episode seeds by the same loop (needs `bash
benchmarks/setup_d3rlpy.sh`). The variants `expert` and `random` are the reference
policies (Maze2D's waypoint expert, the Kitchen's scripted controllers doing the four
targets, and uniform actions) on the same episode seeds. A variant's
score is the mean over training seeds of each seed's mean episode score, +- the standard
error over seeds, for the D4RL plain sum ("d4rl") and, for Maze2D, the after-first-arrival
score ("sticky", see stp/evaluation/scores.py; AntMaze episodes end on arrival, so its one
protocol is D4RL's).
Records are merged into benchmarks/results/<domain>.json (maze2d.json, antmaze.json,
kitchen.json, whose records say `data: "scripted"`), one per (task, variant, protocol,
episode seeds, training steps, AntMaze environment, Maze2D start rule, training seeds),
replacing older ones: a sweep over seed 1 alone writes beside the record over 0 1 2. A
trained variant's records carry `train_seconds`, its mean training wall time over seeds
(STP's summed from log.csv, a baseline's d3rlpy fit), so budgets can be compared, and
STP's records its DiT's `width` and `depth` (`--width` trains another width; a record of
another width stands beside the task's).

    python benchmarks/sweep.py --tasks maze2d-medium --seeds 0 1 2 --episodes 50 \\
        --variants stp stp-no-warm-start stp-no-psi stp-k1-no-warm-start
    python benchmarks/sweep.py --tasks antmaze-medium-play --seeds 0 1 2 \\
        --variants stp stp-no-warm-start

The sweep is a set of jobs: one per task's data, one training per (task, seed, pipeline)
and one evaluation per (task, variant, seed), each waiting for what it reads. Without
--ray they run here one after another; with --ray (the optional extra, `pip install
'stp[ray]'`) each is a Ray task that declares its CPUs and GPUs (--cpus-per-job,
--gpus-per-job), on a local Ray instance (`--ray local`) or a cluster (`--ray auto`, with
--root on a file system every node sees). The records are the same either way.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from _common import OUT, over_seeds, table
from _d3rlpy import ALGOS, baseline_dir, check_cached_baseline, evaluate_baseline
from _data_stamp import check_data_file, stamped_fingerprint
from _jobs import LocalJobs, Needs, RayJobs
from _stp_runs import evaluated, train_or_reuse

from stp.data.generation import generate_if_missing
from stp.envs.maze import MAZE2D_STARTS
from stp.evaluation.references import reference_summary
from stp.planning.config import PlannerConfig
from stp.runs.config import RunConfig, TrainConfig, resolve_config
from stp.tasks import get_task

RESULTS = Path(__file__).parent / "results"


def results_path(task: str) -> Path:
    return RESULTS / f"{get_task(task).domain}.json"


# Planner variants by record name; those in TRAININGS play their own run's planner.
VARIANTS: dict[str, PlannerConfig] = {
    "stp": PlannerConfig(),
    "stp-no-warm-start": PlannerConfig(warm_start=False),
    # the best plan's own first action, the paper's (locomotion's default: the mean of 10)
    "stp-best-action": PlannerConfig(top_actions=1),
    "stp-no-warm-start-best-action": PlannerConfig(warm_start=False, top_actions=1),
    # the previous plan moved one environment step on before the warm start (exact at M = 1)
    "stp-warm-start-shift": PlannerConfig(warm_start_shift=True),
    "stp-no-psi": PlannerConfig(feasibility=False),
    "stp-psi-any": PlannerConfig(feasibility_mode="any"),
    "stp-psi-count": PlannerConfig(feasibility_mode="count"),
    "stp-psi-prefix": PlannerConfig(feasibility_mode="prefix"),
    "stp-k1": PlannerConfig(sampling_steps=1),
    "stp-k2": PlannerConfig(sampling_steps=2),
    "stp-k4": PlannerConfig(sampling_steps=4),
    "stp-k8": PlannerConfig(sampling_steps=8),
    "stp-c1": PlannerConfig(candidates=1),  # one plan, no choice: what the critic adds
    "stp-c100": PlannerConfig(candidates=100),
    # Plans ranked by a TD-learnt V(s) of their states (stp train-value), not the critic.
    "stp-state-value": PlannerConfig(ranking="state-value"),
    "stp-state-value-best-action": PlannerConfig(ranking="state-value", top_actions=1),
    # Plans ranked by IQL's Q of their first action (stp train-value --kind action).
    "stp-action-value": PlannerConfig(ranking="action-value"),
    "stp-action-value-c100": PlannerConfig(ranking="action-value", candidates=100),
    "stp-action-value-c200": PlannerConfig(ranking="action-value", candidates=200),
    "stp-k1-no-warm-start": PlannerConfig(sampling_steps=1, warm_start=False),
    "stp-k2-no-warm-start": PlannerConfig(sampling_steps=2, warm_start=False),
    "stp-arrivals": PlannerConfig(),
    "stp-position-weight-1": PlannerConfig(),
    "stp-position-weight-10": PlannerConfig(),
    "stp-position-weight-30": PlannerConfig(),
    "stp-id256": PlannerConfig(),
    "stp-id64": PlannerConfig(),
    "stp-return-weight-2": PlannerConfig(),
    "stp-timeout-tail": PlannerConfig(),
    "stp-no-timeout-tail": PlannerConfig(),
}
# Variants trained with other settings: (run-name part, how their config differs).
TRAININGS: dict[str, tuple[str, dict[str, Any]]] = {
    "stp-arrivals": ("arrivals", {"data": {"maze_paths": "arrivals"}}),
    "stp-position-weight-1": ("xy1", {"objective": {"position_weight": 1.0}}),
    "stp-position-weight-10": ("xy10", {"objective": {"position_weight": 10.0}}),
    "stp-position-weight-30": ("xy30", {"objective": {"position_weight": 30.0}}),
    # h trained on 256 tuples per step at lr 1e-3 (the rest as stp; AntMaze's and Kitchen's default)
    "stp-id256": ("id256", {"run": {"id_batch_size": 256, "id_lr": 1e-3}}),
    # h trained on the planner's 64 windows per step at its lr (the other domains' default)
    "stp-id64": (
        "id64",
        {"run": {"id_batch_size": TrainConfig.batch_size, "id_lr": TrainConfig.lr}},
    ),
    # each plan's loss weighted exp(2 (R - 1)), Diffusion Veteran's locomotion planner
    "stp-return-weight-2": ("rw2", {"objective": {"return_weight": 2.0}}),
    # the critic target continued past a timed-out episode at its mean reward (locomotion's
    # default), and stopped there (the paper's, the other domains' default)
    "stp-timeout-tail": ("tail", {"run": {"timeout_tail": "mean"}}),
    "stp-no-timeout-tail": ("no-tail", {"run": {"timeout_tail": "none"}}),
}
BASELINES = ALGOS  # d3rlpy baselines, trained on the same files (benchmarks/_d3rlpy.py)
# Maze2D's reference policies (stp/evaluation/references.py): nothing to train.
REFERENCES = ("expert", "random")


def split_variant(variant: str) -> tuple[str, PlannerConfig]:
    """The training (`stp` or a TRAININGS name) and the planner a variant name stands for;
    `<training>-<planner>` joins the two, e.g. `stp-id64-no-warm-start`."""
    if variant in VARIANTS:
        return (variant if variant in TRAININGS else "stp"), VARIANTS[variant]
    for trained in TRAININGS:
        planner = "stp-" + variant.removeprefix(trained + "-")
        if variant.startswith(trained + "-") and planner in VARIANTS and planner not in TRAININGS:
            return trained, VARIANTS[planner]
    raise ValueError(
        f"unknown variant {variant!r}: use one of {', '.join(sorted(VARIANTS))}, "
        "or a training variant joined to a planner one (e.g. stp-id64-no-warm-start)"
    )


def variant_name(text: str) -> str:
    """argparse type of --variants: a known or joined variant name."""
    if text in (*BASELINES, *REFERENCES):
        return text
    try:
        split_variant(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def train_config(
    task: str,
    seed: int,
    steps: int | None,
    root: Path,
    variant: str = "stp",
    base: TrainConfig | None = None,
    width: int | None = None,
) -> RunConfig:
    """The resolved config of one run, `<root>/<task>[-<name>]-seed<S>` (see TRAININGS).

    `base` holds every other setting (the defaults when None; a test's tiny data and sizes);
    `width` resizes its DiT (None: base's, by default the task's).
    """
    base = base or TrainConfig()
    name, changes = TRAININGS.get(variant, ("", {}))
    parts = {
        section: dataclasses.replace(getattr(base, section), **changes.get(section, {}))
        for section in ("data", "objective")
    }
    return resolve_config(
        dataclasses.replace(
            base,
            **changes.get("run", {}),
            task=task,
            steps=steps,
            seed=seed,
            width=base.width if width is None else width,
            run_dir=root / "-".join(filter(None, (task, name, f"seed{seed}"))),
            **parts,
        )
    )


def prepared_data(config: TrainConfig) -> Path | None:
    """Job: generate the run's dataset if it is not on disk (one job per task, so that
    trainings of several seeds never generate the same file at once)."""
    data = config.data
    if data.source != "generated" or data.path is not None or data.minari_id is not None:
        return None
    task = get_task(config.task)
    return generate_if_missing(task, data.num_transitions, data.seed, data.data_dir, False)


def trained_run(
    config: RunConfig, data_file: Path | None, device: str = "cpu", progress: bool = True
) -> Path:
    """Job: train (or resume, or reuse) one run; returns its directory.

    `data_file` is the data job's result: this job waits for it, and the run is stamped
    with it (None: the run reads a file the sweep did not generate, and is not stamped).
    """
    return train_or_reuse(config, progress=progress, device=device, data_file=data_file)


@dataclass(frozen=True)
class Sweep:
    """Tasks x training seeds x planner variants, and how long each run trains and plays."""

    tasks: list[str]
    seeds: list[int]
    variants: list[str]
    steps: int | None  # training steps (None: the task's)
    episodes: int
    episode_seed: int  # first episode seed
    root: Path | None  # run directories: <root>/<task>[-<name>]-seed<S>; runs/<domain>
    baseline_steps: int = 200_000  # gradient steps of the d3rlpy baselines
    width: int | None = None  # DiT width of STP's runs (None: the task's)


def run_sweep(
    sweep: Sweep,
    jobs: LocalJobs | RayJobs,
    device: str = "cpu",
    needs: Needs = Needs(),  # noqa: B008
    base: TrainConfig | None = None,
) -> list[dict]:
    """Every record of `sweep` (one per task, variant and protocol), its jobs run by `jobs`.

    All jobs are submitted before any result is awaited, so Ray runs what it can at once.
    """

    def root(task: str) -> Path:
        return sweep.root or Path("runs") / get_task(task).domain

    planners = [v for v in sweep.variants if v not in (*BASELINES, *REFERENCES)]

    def training(variant: str) -> str:
        return split_variant(variant)[0]

    configs = {
        (task, seed, trained): train_config(
            task, seed, sweep.steps, root(task), trained, base, sweep.width
        )
        for task in sweep.tasks
        for trained in sorted({training(v) for v in planners})
        for seed in sweep.seeds
    }
    first = {
        task: train_config(
            task, sweep.seeds[0], sweep.steps, root(task), base=base, width=sweep.width
        )
        for task in sweep.tasks
    }
    trains = planners or any(v in BASELINES for v in sweep.variants)
    data = {
        task: jobs.submit(prepared_data, first[task], needs=Needs(cpus=1)) if trains else None
        for task in first
    }
    progress = isinstance(jobs, LocalJobs)  # no progress bars from Ray's workers
    runs = {
        key: jobs.submit(trained_run, config, data[key[0]], device, progress, needs=needs)
        for key, config in configs.items()
    }
    evaluations: dict[tuple[str, str], list[Any]] = {}
    for task in sweep.tasks:
        for variant in sweep.variants:
            if variant in REFERENCES:
                evaluations[(task, variant)] = [
                    jobs.submit(
                        reference_evaluated,
                        task,
                        variant,
                        sweep.episodes,
                        sweep.episode_seed,
                        needs=Needs(cpus=1),
                    )
                ]
                continue
            if variant in BASELINES:
                evaluations[(task, variant)] = [
                    jobs.submit(
                        baseline_evaluated,
                        task,
                        variant,
                        seed,
                        sweep,
                        root(task),
                        data[task],
                        needs=Needs(cpus=needs.cpus),
                    )
                    for seed in sweep.seeds
                ]
                continue
            evaluations[(task, variant)] = [
                jobs.submit(
                    evaluated,
                    runs[(task, seed, training(variant))],
                    dataclasses.replace(split_variant(variant)[1]),
                    sweep.episodes,
                    sweep.episode_seed,
                    device,
                    needs=needs,
                )
                for seed in sweep.seeds
            ]
    files = {task: jobs.gather([h])[0] if h is not None else None for task, h in data.items()}
    rows = []
    for (task, variant), handles in evaluations.items():
        rows += records(
            task, variant, jobs.gather(handles), sweep, first[task].environment, files[task]
        )
    return rows


def behaviour_score(data_file: Path | None) -> float | None:
    """The normalised mean episode score of a generated locomotion file's data, which STP
    should beat on the medium files; None for other files."""
    if data_file is None:
        return None
    import h5py

    with h5py.File(data_file, "r") as f:
        score = f.attrs.get("behaviour_score")
    return None if score is None else round(float(score), 2)


def reference_evaluated(task: str, policy: str, episodes: int, seed: int) -> dict:
    """Job: a reference policy's episodes (Maze2D, Kitchen), in the fields of an STP
    evaluation JSON."""
    spec = get_task(task)
    summary = reference_summary(spec, policy, episodes, seed)
    starts = {"starts": MAZE2D_STARTS} if spec.domain == "maze2d" else {}
    return {**summary.to_dict(), "train_step": None, **starts}


def baseline_evaluated(
    task: str, algo: str, seed: int, sweep: Sweep, root: Path, data_file: Path | None
) -> dict:
    """Job: a d3rlpy baseline's evaluation, in the fields of an STP evaluation JSON.

    Cached beside its exported policy; `data_file` is passed so the job waits for the data,
    and a cached evaluation of a policy stamped with another file is refused.
    """
    out = baseline_dir(task, algo, sweep.baseline_steps, seed, root)
    cached = out / f"eval-n{sweep.episodes}-seed{sweep.episode_seed}.json"
    if cached.exists():  # of the policy there: the current recipe's, on the current file
        check_cached_baseline(out, task, algo, sweep.baseline_steps)
        if data_file is not None:
            check_data_file(out, data_file)
    else:
        result = evaluate_baseline(
            task, algo, sweep.baseline_steps, seed, sweep.episodes, root, sweep.episode_seed
        )
        summary = dataclasses.asdict(result.summary)
        summary.update(train_step=sweep.baseline_steps, train_seconds=result.train_seconds)
        out.mkdir(parents=True, exist_ok=True)
        cached.write_text(json.dumps(summary, indent=2) + "\n")
    return {**json.loads(cached.read_text()), "data_fingerprint": stamped_fingerprint(out)}


def records(
    task: str,
    variant: str,
    results: list[dict],
    sweep: Sweep,
    environment: str | None = None,
    data_file: Path | None = None,
) -> list[dict]:
    """One record per protocol from the per-seed evaluation JSONs; AntMaze's carry the
    environment they were evaluated in (`env`: "d4rl" or "gymnasium-robotics"), those on
    a generated locomotion file its data's own score (`data_behaviour_score`), and those whose
    every seed was trained on one stamped file its fingerprint (`data_fingerprint`)."""
    behaviour = behaviour_score(data_file) if get_task(task).domain == "locomotion" else None
    # The file every seed was trained on, where each seed's training is stamped with it.
    stamps = {r.get("data_fingerprint") for r in results}
    fingerprint = stamps.pop() if len(stamps) == 1 else None
    out = []
    # Each seed's training time, or None where one seed's is unknown.
    known = [r["train_seconds"] for r in results if r.get("train_seconds") is not None]
    seconds = known if len(known) == len(results) else None
    for protocol, key in (("d4rl", "score_mean"), ("sticky", "sticky_score_mean")):
        if any(r.get(key) is None for r in results):
            continue  # no sticky protocol outside Maze2D
        per_seed = [r[key] for r in results]
        mean, se = over_seeds(per_seed)
        out.append(
            {
                "task": task,
                "variant": variant,
                "protocol": protocol,
                "score_mean": round(mean, 2),
                "score_se": None if se is None else round(se, 2),
                "seeds": len(results),
                "training_seeds": None if variant in REFERENCES else list(sweep.seeds),
                "episodes": results[0]["episodes"],
                "episode_seeds": f"{sweep.episode_seed}..{sweep.episode_seed + sweep.episodes - 1}",
                "per_seed": [round(v, 2) for v in per_seed],
                "success_rate": None
                if any(r["success_rate"] is None for r in results)  # the kitchen reports none
                else round(float(np.mean([r["success_rate"] for r in results])), 3),
                "train_steps": results[0]["train_step"],
                **(
                    {"train_seconds": round(float(np.mean(seconds)), 1)}
                    if seconds is not None
                    else {}
                ),
                **({"planner": planner_label(results[0])} if "planner" in results[0] else {}),
                "preset": "d3rlpy"
                if variant in BASELINES
                else "reference"
                if variant in REFERENCES
                else "cpu",
                # STP's DiT (the cpu preset's is 64 x 2; the task may widen it)
                **({k: results[0][k] for k in ("width", "depth")} if "width" in results[0] else {}),
                "date": time.strftime("%Y-%m-%d", time.gmtime()),
                **({"env": environment} if environment is not None else {}),
                # kitchen files here are made by scripted controllers, not D4RL's people
                **({"data": "scripted"} if get_task(task).collector == "kitchen-scripts" else {}),
                **({"starts": results[0]["starts"]} if "starts" in results[0] else {}),
                **({"data_behaviour_score": behaviour} if behaviour is not None else {}),
                **({"data_fingerprint": fingerprint} if fingerprint is not None else {}),
            }
        )
    return out


def planner_label(result: dict) -> str:
    """The resolved planner an evaluation JSON was made with, e.g. K2-C30-warm-fea5prefix."""
    return PlannerConfig(**result["planner"]).label()


# What makes two records the same measurement: a sweep over other training seeds (seed 1
# alone, say) writes a record beside the one over 0 1 2 instead of replacing it.
MERGE_KEY = (
    "task", "variant", "protocol", "episode_seeds", "train_steps", "env", "starts",
    "training_seeds", "width", "depth",
)  # fmt: skip


def merge(new: list[dict], path: Path) -> None:
    """Replace the records of the same `MERGE_KEY` in `path`."""
    old = json.loads(path.read_text()) if path.exists() else []

    def key(record: dict) -> str:
        return json.dumps([record.get(k) for k in MERGE_KEY])

    fresh = {key(r) for r in new}
    kept = [r for r in old if key(r) not in fresh]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(kept + new, indent=2) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--tasks", nargs="+", default=["maze2d-umaze", "maze2d-medium"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument(
        "--variants",
        nargs="+",
        default=["stp"],
        type=variant_name,
        metavar="VARIANT",
        help=f"{', '.join(sorted([*VARIANTS, *BASELINES, *REFERENCES]))}, or a training "
        "variant joined to a planner one (stp-id64-no-warm-start)",
    )
    parser.add_argument(
        "--baseline-steps", type=int, default=200_000, help="gradient steps of bc, iql and td3bc"
    )
    parser.add_argument("--steps", type=int, default=None, help="training steps (task default)")
    parser.add_argument(
        "--width",
        type=int,
        default=None,
        help="STP's DiT width (task default; as with "
        "--steps, runs of another width need another --root)",
    )
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument(
        "--episode-seed", type=int, default=0, help="first episode seed (tune on 1000+)"
    )
    parser.add_argument("--root", type=Path, default=None, help="default: runs/<domain>")
    parser.add_argument("--no-save", action="store_true", help="print only (for tuning)")
    parser.add_argument("--device", default="cpu", help="auto, cpu, cuda, cuda:N or mps")
    parser.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="run the jobs as Ray tasks: 'local' starts Ray here, 'auto' joins this "
        "machine's cluster, or a cluster address (needs `pip install 'stp[ray]'`)",
    )
    parser.add_argument("--cpus-per-job", type=float, default=1.0, help="with --ray")
    parser.add_argument(
        "--gpus-per-job",
        type=float,
        default=None,
        help="with --ray (fractions share a GPU); default 1 with --device cuda, else 0",
    )
    args = parser.parse_args()
    sweep = Sweep(
        args.tasks, args.seeds, args.variants, args.steps, args.episodes, args.episode_seed,
        args.root, args.baseline_steps, args.width,
    )  # fmt: skip
    gpus = args.gpus_per_job
    if gpus is None:
        gpus = 1.0 if args.device.startswith("cuda") else 0.0
    jobs = LocalJobs() if args.ray is None else RayJobs(None if args.ray == "local" else args.ray)
    try:
        rows = run_sweep(sweep, jobs, args.device, Needs(args.cpus_per_job, gpus))
    finally:
        if isinstance(jobs, RayJobs):
            jobs.close()
    if not args.no_save:
        for task in args.tasks:
            merge([r for r in rows if r["task"] == task], results_path(task))
    for r in rows:
        print(
            f"{r['task']} {r['variant']} {r['protocol']}: {r['score_mean']} ± {r['score_se']} "
            f"({r['per_seed']})",
            flush=True,
        )
    shown = [{k: r[k] for k in ("task", "variant", "protocol", "score_mean", "score_se",
              "seeds", "episodes", "success_rate")} for r in rows]  # fmt: skip
    print(table(shown))
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{get_task(args.tasks[0]).domain}.md").write_text(table(shown) + "\n")


if __name__ == "__main__":
    main()
