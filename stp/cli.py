"""The `stp` command. Thin: every subcommand calls the package's pieces in order."""

from __future__ import annotations

import os
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, NoReturn

import tyro

from stp.data.generate.behaviour_config import BehaviourConfig
from stp.planning.config import PlannerConfig
from stp.runs.config import TrainConfig
from stp.storage import check_writable, describe_os_error
from stp.training.value_config import ValueConfig


@dataclass
class Generate:
    """Generate a task's dataset the way D4RL made it, into the data directory.

    Maze2D: D4RL's waypoint controller. Locomotion: a SAC behaviour policy stopped at
    --target-score ("medium", collected by it; "medium-replay", its replay
    buffer); the policy is trained once per robot and seed and saved under behaviour/.
    AntMaze: in D4RL's AntMaze, breadth-first-search waypoints followed by a
    direction-following SAC ant of D4RL's physics, stp's shipped one for seed 0, else
    trained once per seed (150k steps, about 20 minutes on a CPU core) and saved there too.
    Kitchen: scripted Franka controllers doing the subtasks (not D4RL's human
    demonstrations).
    """

    task: tyro.conf.Positional[str]  # task name, e.g. maze2d-umaze or hopper-medium
    # transitions; default D4RL's size: maze2d 1M / 2M / 4M, antmaze 1M, locomotion
    # medium 1M, kitchen 137k (medium-replay: set by its SAC run's replay buffer)
    num_transitions: int | None = None
    seed: int = 0  # collection seed; the same seed gives the same file
    data_dir: Path | None = None  # default: $STP_DATA_DIR or ~/.cache/stp
    behaviour: BehaviourConfig = field(default_factory=BehaviourConfig)  # locomotion only
    # AntMaze: train the low-level ant here (when the data directory has none) instead
    # of installing the one stp ships for seed 0
    train_ant: bool = False


@dataclass
class Reference:
    """Measure a scripted expert's and a random policy's returns (Maze2D, Kitchen)."""

    task: tyro.conf.Positional[str]  # a maze2d or kitchen task
    episodes: int = 20  # episodes per policy
    seed: int = 0  # first episode's reset seed


DataCommand = (
    Annotated[Generate, tyro.conf.subcommand("generate")]
    | Annotated[Reference, tyro.conf.subcommand("reference")]
)


@dataclass
class Runtime:
    """Where and how a command computes: not part of the run, so a run moves between devices."""

    device: str = "auto"  # auto (CUDA if present, else CPU), cpu, cuda, cuda:N or mps
    bf16: bool = False  # bf16 autocast of the training forward passes; CUDA only, refused elsewhere
    # torch's CPU threads (default: one per core that other work leaves free, sampled at
    # the start; stp/threads.py). Results are the same at any count.
    threads: int | None = None


def _use_threads(threads: int | None) -> None:
    """Set torch's threads for this command (evaluation JSONs record the count)."""
    from stp.threads import usable_cores, use_threads, users_threads

    count = use_threads(threads)
    if threads is None and users_threads() is None and count < usable_cores():
        print(
            f"stp: other work is using the CPU; running on {count} torch thread(s) "
            "(--threads N to choose)",
            file=sys.stderr,
        )


@dataclass
class EvalOptions:
    episodes: int = 150  # evaluation episodes (the paper: 150 seeds)
    parallel: int = 50  # environments stepped together (one planner call for all)
    seed: int = 0  # episode i is reset with seed + i
    plot: bool = True  # draw maze pictures of a few episodes (mazes only)
    # GIFs of the first N episodes beside the JSON (MuJoCo tasks; rendered headless with
    # EGL, or OSMesa with MUJOCO_GL=osmesa); N <= --parallel
    video: int = 0


def _evaluate(run_dir: Path, planner: PlannerConfig, options: EvalOptions, device: str) -> Path:
    """Evaluate, print the score table (before any file is written), return the JSON path."""
    from stp.evaluation.evaluate import evaluate_run

    _, out = evaluate_run(
        run_dir,
        planner,
        options.episodes,
        options.seed,
        options.parallel,
        plot=options.plot,
        announce=print,
        device=device,
        videos=options.video,
    )
    return out


def tasks_command() -> None:
    """Print the task registry: planning settings and D4RL references per task."""
    from stp.tasks import TASKS

    print("| task | env | H | M | K | C | Psi | episode | ref min | ref max | data | train steps |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for t in TASKS.values():
        data = "generated" if t.collector else (t.minari_id or t.d4rl_name)
        psi = t.feasibility_mode if t.maze is not None else "-"  # the wall penalty's rule
        print(
            f"| {t.name} | {t.env_id} | {t.horizon} | {t.stride} | {t.sampling_steps} | "
            f"{t.candidates} | {psi} | {t.episode_length} | {t.ref_min_score:g} | "
            f"{t.ref_max_score:g} | {data} | {t.train_steps} |"
        )


def data_command(command: tyro.conf.OmitArgPrefixes[DataCommand]) -> None:
    """Generate datasets or measure reference returns."""
    from stp.data.minari_tasks import task_named

    task = task_named(command.task)
    _after_interrupt(lambda: "run the same command again; it starts over")
    if isinstance(command, Generate):
        from stp.data.generation import generate_dataset

        tick = time.perf_counter()
        path = generate_dataset(
            task,
            command.num_transitions,
            command.seed,
            command.data_dir,
            behaviour=command.behaviour,
            train_ant=command.train_ant,
        )
        print(f"wrote {path} in {time.perf_counter() - tick:.1f} s")
        return
    from stp.evaluation.references import reference_returns
    from stp.evaluation.scores import format_table

    results = reference_returns(task, command.episodes, command.seed)
    print(format_table(list(results.items())))


def train_command(
    config: Annotated[TrainConfig, tyro.conf.arg(name="")] = TrainConfig(),  # noqa: B008
    resume: Path | None = None,
    runtime: Annotated[Runtime, tyro.conf.arg(name="")] = Runtime(),  # noqa: B008
) -> Path:
    """Train the shortcut planner, critic and inverse dynamics of TASK in one stage.

    With --resume RUN_DIR the run's saved config is used and TASK and the other options
    are ignored, except --steps, which moves the run's end (to train it further), and
    --device / --bf16, which say where it runs. Under `torchrun --nproc-per-node N -m stp
    train ...` it trains data-parallel: --batch-size is per process, so the global batch
    is N x --batch-size.
    """
    from stp.runs.config import resolve_config
    from stp.training.distributed import launched_rank
    from stp.training.trainer import resume_training, train

    device, bf16 = runtime.device, runtime.bf16
    _use_threads(runtime.threads)
    if resume is not None:
        _after_interrupt(lambda: _resume_hint(resume))
        run_dir = resume_training(resume, config.steps, device=device, bf16=bf16)
    else:
        run_config = resolve_config(config)
        _after_interrupt(lambda: _resume_hint(run_config.run_dir))
        run_dir = train(run_config, device=device, bf16=bf16)
    if launched_rank() == 0:
        print(f"run directory: {run_dir}")
    return run_dir


def train_value_command(
    run_dir: tyro.conf.Positional[Path],
    config: Annotated[ValueConfig, tyro.conf.arg(name="")] = ValueConfig(),  # noqa: B008
    threads: int | None = None,  # torch's CPU threads (default: the free cores); see stp train
) -> None:
    """Train a run's state value V(s) by TD(0), for `stp evaluate RUN_DIR --ranking
    state-value` (Diffusion Veteran's locomotion ranking), or with --kind action IQL's
    Q(s, a), for --ranking action-value. Run again to resume it."""
    from stp.training.distributed import refuse_torchrun
    from stp.training.value import train_value

    refuse_torchrun("train-value")
    _use_threads(threads)
    name = f"{config.kind}_value.pt"
    _after_interrupt(lambda: f"run the same command again; it resumes from {name}")
    print(f"{config.kind} value: {train_value(run_dir, config)}")


def evaluate_command(
    run_dir: tyro.conf.Positional[Path],
    planner: Annotated[PlannerConfig, tyro.conf.arg(name="")] = PlannerConfig(),  # noqa: B008
    options: Annotated[EvalOptions, tyro.conf.arg(name="")] = EvalOptions(),  # noqa: B008
    device: str = "auto",  # auto (CUDA if present, else CPU), cpu, cuda, cuda:N or mps
    threads: int | None = None,  # torch's CPU threads (default: the free cores); see stp train
) -> None:
    """Evaluate a run: D4RL-normalised score (mean ± s.e.), returns, success rate."""
    from stp.training.distributed import refuse_torchrun

    refuse_torchrun("evaluate")
    _use_threads(threads)
    _after_interrupt(lambda: "run the same command again; the evaluation starts over")
    print(f"results: {_evaluate(run_dir, planner, options, device)}")


def run_command(
    config: Annotated[TrainConfig, tyro.conf.arg(name="")] = TrainConfig(),  # noqa: B008
    planner: Annotated[PlannerConfig, tyro.conf.arg(prefix_name=True)] = PlannerConfig(),  # noqa: B008
    evaluation: EvalOptions = EvalOptions(episodes=50),  # noqa: B008
    runtime: Annotated[Runtime, tyro.conf.arg(name="")] = Runtime(),  # noqa: B008
) -> None:
    """The main job: generate data if absent, train, evaluate, print the score table.

    It evaluates 50 episodes by default so that it finishes in minutes on a CPU; pass
    --evaluation.episodes 150 for the paper's protocol. An interrupted run resumes. With
    --planner.ranking state-value or action-value it trains the run's V(s) or Q(s, a)
    (`stp train-value`) too.
    --device applies to training and evaluation alike.
    """
    from stp.data.generation import generate_if_missing
    from stp.device import check_bf16, resolve_device
    from stp.runs.config import resolve_config
    from stp.tasks import get_task
    from stp.training.distributed import refuse_torchrun
    from stp.training.resuming import resumes
    from stp.training.trainer import train

    refuse_torchrun("run")
    _after_interrupt(
        lambda: (
            "run the same command again: training resumes from its last checkpoint "
            "(data generation and evaluation start over)"
        )
    )
    check_bf16(runtime.bf16, resolve_device(runtime.device))  # before minutes of data
    _use_threads(runtime.threads)
    tick = time.perf_counter()
    config = resolve_config(config)
    resume = resumes(config)  # checked before minutes of data generation
    check_writable(config.run_dir, what="the run")  # so is the run's folder
    data = config.data
    if data.source == "generated" and data.path is None and data.minari_id is None:
        generate_if_missing(get_task(config.task), data.num_transitions, data.seed, data.data_dir)
    generated = time.perf_counter()
    run_dir = train(config, resume=resume, device=runtime.device, bf16=runtime.bf16)
    if planner.value_kind is not None:  # its value first, at `stp train-value`'s defaults
        from stp.training.value import train_value

        train_value(run_dir, ValueConfig(kind=planner.value_kind))
    trained = time.perf_counter()
    out = _evaluate(run_dir, planner, evaluation, runtime.device)
    done = time.perf_counter()
    print(f"run directory: {run_dir} (results: {out})")
    print(
        f"wall time: data {generated - tick:.0f} s, train {trained - generated:.0f} s, "
        f"evaluate {done - trained:.0f} s"
    )


# What to type after Ctrl-C; each command says it before its long work.
_interrupt_hint: list[Callable[[], str]] = []


def _after_interrupt(hint: Callable[[], str]) -> None:
    _interrupt_hint[:] = [hint]


def _resume_hint(run_dir: Path) -> str:
    from stp.runs.run_dir import RunPaths

    if RunPaths(Path(run_dir)).checkpoints():
        return f"continue it with `stp train --resume {run_dir}`"
    return "no checkpoint was written yet; run the same command again to start over"


def main(argv: list[str] | None = None) -> None:
    try:
        tyro.extras.subcommand_cli_from_dict(
            {
                "tasks": tasks_command,
                "data": data_command,
                "train": train_command,
                "train-value": train_value_command,
                "evaluate": evaluate_command,
                "run": run_command,
            },
            prog="stp",
            args=argv,
            config=(tyro.conf.OmitSubcommandPrefixes,),
        )
    # A user's error (DatasetError and CheckpointError are ValueErrors): one line, exit 2.
    except (FileExistsError, FileNotFoundError, ValueError) as error:
        print(f"stp: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        hint = _interrupt_hint[0]() if _interrupt_hint else "run the same command again"
        print(f"stp: interrupted; {hint}", file=sys.stderr)
        raise SystemExit(130) from None
    except BrokenPipeError:  # the reader of our output went away (`stp tasks | head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(1) from None
    except OSError as error:
        message = describe_os_error(error)
        if message is None:
            _report_bug(error)
        print(f"stp: error: {message}", file=sys.stderr)
        raise SystemExit(2) from None
    except Exception as error:
        _report_bug(error)


def _report_bug(error: BaseException) -> NoReturn:
    """A bug, not a user error: one line, and the traceback kept in a file for the report."""
    log = Path(tempfile.gettempdir()) / f"stp-error-{time.strftime('%Y%m%d-%H%M%S')}.log"
    log.write_text("".join(traceback.format_exception(error)))
    message = (str(error).splitlines() or [""])[0]
    print(
        f"stp: unexpected error: {type(error).__name__}: {message} "
        f"(traceback in {log}; files already written are intact); please report it",
        file=sys.stderr,
    )
    raise SystemExit(1) from None


if __name__ == "__main__":
    main()
