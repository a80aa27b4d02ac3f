"""Faults of a user's machine, made for real: full and read-only disks (a tmpfs and a bind
mount in a private mount namespace, where this runs as root), a file standing where a
folder should be, lost checkpoints, Ctrl-C, and values no option should take."""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from cli_errors import one_line_error

from stp.cli import main
from stp.data.d4rl import load_d4rl, write_d4rl
from stp.data.episodes import DatasetError
from stp.runs.run_dir import RunPaths, load_run

STP = [sys.executable, "-m", "stp"]


def _can_mount(tmp_path: Path) -> bool:
    if shutil.which("unshare") is None:
        return False
    probe = tmp_path / "probe"
    probe.mkdir()
    script = f"mount -t tmpfs -o size=64k tmpfs {probe}"
    return (
        subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True).returncode == 0
    )


@pytest.fixture
def mounts(tmp_path: Path):
    """Runs a shell script in a private mount namespace (skips where that is not allowed)."""
    if not _can_mount(tmp_path):
        pytest.skip("needs root and unshare -m to mount a tmpfs")

    def run(script: str, timeout: float = 300) -> subprocess.CompletedProcess:
        return subprocess.run(
            ["unshare", "-m", "sh", "-c", script],
            capture_output=True,
            text=True,
            timeout=timeout,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )

    return run


def _stp(*argv: object) -> str:
    return shlex.join([*STP, *map(str, argv)])


def _last_line(text: str) -> str:
    return text.replace("\r", "\n").strip().splitlines()[-1]


def _train_argv(tiny_data_dir: Path, run_dir: Path, steps: int) -> list[object]:
    return [
        "train", "maze2d-umaze", "--data.data-dir", tiny_data_dir, "--data.num-transitions",
        3000, "--horizon", 8, "--stride", 5, "--batch-size", 16, "--steps", steps,
        "--checkpoint-every", 5, "--log-every", 1, "--run-dir", run_dir,
    ]  # fmt: skip


# --- full and read-only disks -----------------------------------------------------------


def test_generation_into_a_tiny_disk_is_refused_before_the_work(tmp_path: Path, mounts):
    disk = tmp_path / "disk"
    disk.mkdir()
    tick = time.perf_counter()
    out = mounts(
        f"mount -t tmpfs -o size=100k tmpfs {disk} && "
        f"{_stp('data', 'generate', 'maze2d-umaze', '--data-dir', disk)}; "
        f"echo rc=$?; ls -A {disk}"
    )
    assert time.perf_counter() - tick < 60  # 1M transitions would take minutes
    assert "rc=2" in out.stdout, out.stderr
    assert out.stdout.strip().endswith("rc=2")  # the folder is left empty
    line = _last_line(out.stderr)
    assert line.startswith("stp: error: ") and str(disk) in line and "free disk space" in line


def test_generation_that_fills_the_disk_at_the_write_leaves_nothing(tmp_path: Path, mounts):
    disk = tmp_path / "disk"
    disk.mkdir()
    out = mounts(
        f"mount -t tmpfs -o size=120k tmpfs {disk} && "
        f"{_stp('data', 'generate', 'maze2d-umaze', '--num-transitions', 6000, '--data-dir', disk)}"
        f"; echo rc=$?; ls -A {disk}"
    )
    assert out.stdout.strip().endswith("rc=2"), out.stdout + out.stderr  # no .tmp left
    line = _last_line(out.stderr)
    assert line.startswith("stp: error: ") and "the dataset need about" in line


def test_generation_into_a_read_only_folder(tmp_path: Path, mounts):
    folder = tmp_path / "ro"
    folder.mkdir()
    out = mounts(
        f"mount --bind {folder} {folder} && mount -o remount,bind,ro {folder} && "
        f"{_stp('data', 'generate', 'maze2d-umaze', '--data-dir', folder / 'data')}; echo rc=$?"
    )
    assert out.stdout.strip().endswith("rc=2"), out.stderr
    line = _last_line(out.stderr)
    assert line.startswith("stp: error: ") and "read-only" in line.lower()


def test_a_data_dir_through_a_file(tmp_path: Path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("not a folder")
    argv = ["data", "generate", "maze2d-umaze", "--data-dir", str(a_file / "sub")]
    err = one_line_error(argv, capsys)
    assert str(a_file) in err and "is a file" in err


def test_training_on_a_full_disk_keeps_last_pt_and_resumes_once_there_is_room(
    tiny_data_dir: Path, tmp_path: Path, mounts
):
    disk = tmp_path / "disk"
    disk.mkdir()
    run = disk / "run"
    ckpt = run / "checkpoints"
    # A checkpoint of the cpu preset takes about 6.4 MB: 16 MB hold last.pt and the
    # first periodic one, but not the temporary file of the second last.pt.
    out = mounts(
        f"mount -t tmpfs -o size=16m tmpfs {disk} && "
        f"{_stp(*_train_argv(tiny_data_dir, run, 30))}; echo rc=$?; ls -A {ckpt}; "
        f"echo steps=$({sys.executable} -c 'import torch,sys; print(torch.load(sys.argv[1], "
        f'weights_only=False)["meta"]["step"])\' {ckpt / "last.pt"}); '
        f"head -1 {run / 'log.csv'}; "
        f"mount -o remount,size=64m {disk} && "
        f"{_stp('train', '--resume', run)} > /dev/null; echo resumed=$?; "
        f"cut -d, -f1 {run / 'log.csv'} | tr '\\n' ' '; echo; ls -A {ckpt}"
    )
    lines = out.stdout.splitlines()
    assert "rc=2" in lines, out.stdout + out.stderr
    first_error = [x for x in out.stderr.replace("\r", "\n").splitlines() if "stp: error" in x]
    assert len(first_error) == 1
    assert "could not write the checkpoint" in first_error[0]
    assert f"{ckpt / 'last.pt'} is intact" in first_error[0]
    assert f"stp train --resume {run}" in first_error[0]
    listing = lines[lines.index("rc=2") + 1 : lines.index("rc=2") + 3]
    assert sorted(listing) == ["last.pt", "step_00000005.pt"]  # no temporary file
    assert "steps=5" in lines
    assert lines[lines.index("steps=5") + 1].startswith("step,loss_fm")  # header kept
    assert "resumed=0" in lines, out.stderr
    logged = lines[lines.index("resumed=0") + 1].split()
    assert logged == ["step", *map(str, range(1, 31))]  # every step once, in order
    assert not any(".tmp" in x for x in lines[lines.index("resumed=0") + 2 :])


def test_a_run_on_a_read_only_mount(tiny_run: Path, tmp_path: Path, mounts):
    run_dir = tiny_run
    folder = run_dir.parent
    out = mounts(
        f"mount --bind {folder} {folder} && mount -o remount,bind,ro {folder} && "
        f"{_stp('train', '--resume', run_dir, '--steps', 40)}; echo rc=$?; "
        f"{_stp('evaluate', run_dir, '--episodes', 2)}; echo rc=$?"
    )
    assert out.stdout.count("rc=2") == 2, out.stdout + out.stderr
    errors = [x for x in out.stderr.splitlines() if x.startswith("stp: error: ")]
    assert len(errors) == 2 and all("read-only" in x.lower() for x in errors), out.stderr
    assert "please report it" not in out.stderr


def test_training_on_a_disk_too_small_for_a_checkpoint_is_refused_before_the_steps(
    tiny_data_dir: Path, tmp_path: Path, mounts
):
    disk = tmp_path / "disk"
    disk.mkdir()
    run = disk / "run"
    # 4 MB cannot take one checkpoint of the cpu preset (6.4 MB) and its temporary file;
    # 100k steps would run for many minutes.
    tick = time.perf_counter()
    out = mounts(
        f"mount -t tmpfs -o size=4m tmpfs {disk} && "
        f"{_stp(*_train_argv(tiny_data_dir, run, 100_000))}; echo rc=$?; "
        f"find {run} -type f | sort"
    )
    assert time.perf_counter() - tick < 120
    lines = out.stdout.splitlines()
    assert "rc=2" in lines, out.stdout + out.stderr
    line = _last_line(out.stderr)
    assert line.startswith("stp: error: ") and str(run / "checkpoints") in line
    assert "checkpoints need about" in line and "free disk space" in line
    assert lines[lines.index("rc=2") + 1 :] == [str(run / "run.lock")]  # no log, no .tmp


def test_evaluation_on_a_full_disk_is_refused_before_the_rollouts(
    tiny_run: Path, tmp_path: Path, mounts
):
    run_dir = tiny_run
    disk = tmp_path / "disk"
    disk.mkdir()
    copy = disk / "run"
    out = mounts(
        f"mount -t tmpfs -o size=2m tmpfs {disk} && cp -r {run_dir} {copy} && "
        f"(dd if=/dev/zero of={disk / 'filler'} bs=4k 2> /dev/null; true) && "
        f"{_stp('evaluate', copy, '--episodes', 2000, '--parallel', 2)}; echo rc=$?; "
        f"ls -A {copy / 'eval'}"
    )
    assert out.stdout.strip().endswith("rc=2"), out.stdout + out.stderr  # eval/ left empty
    line = _last_line(out.stderr)
    assert line.startswith("stp: error: ") and str(copy / "eval") in line
    assert "free disk space" in line
    assert "evaluate" not in out.stderr.split("stp: error:")[0]  # no progress bar started


def test_stp_run_on_an_unwritable_folder_fails_before_generating_data(tmp_path: Path, mounts):
    folder, data = tmp_path / "ro", tmp_path / "data"
    folder.mkdir()
    data.mkdir()
    tick = time.perf_counter()
    out = mounts(
        f"mount --bind {folder} {folder} && mount -o remount,bind,ro {folder} && "
        f"{_stp('run', 'maze2d-umaze', '--run-dir', folder / 'run', '--data.data-dir', data)}; "
        f"echo rc=$?; "
        f"{_stp('run', 'maze2d-umaze', '--run-dir', data / 'run', '--data.data-dir', folder)}; "
        f"echo rc=$?; ls -A {data}"
    )
    assert time.perf_counter() - tick < 120  # 1M transitions would take minutes
    lines = out.stdout.splitlines()
    assert lines.count("rc=2") == 2, out.stdout + out.stderr
    assert lines[-1] == "run"  # the second run's folder: no dataset was written anywhere
    errors = [x for x in out.stderr.splitlines() if x.startswith("stp: error: ")]
    assert len(errors) == 2 and all("read-only" in x.lower() for x in errors), out.stderr
    assert str(folder / "run") in errors[0] and str(folder) in errors[1]


def test_a_folder_where_log_csv_should_be(tiny_data_dir: Path, tmp_path: Path, capsys):
    run = tmp_path / "run"
    (run / "log.csv").mkdir(parents=True)
    err = one_line_error(list(map(str, _train_argv(tiny_data_dir, run, 5))), capsys)
    assert err.startswith(f"stp: error: {run / 'log.csv'}: Is a directory; a folder stands")
    assert not [p for p in run.rglob("*") if ".tmp" in p.name]


def _without_permission_bypass() -> list[str]:
    """A command prefix under which file permissions hold, for root too (no DAC override)."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("needs setpriv to drop root's permission-bypass capabilities")
    return ["setpriv", "--bounding-set=-dac_override,-dac_read_search"]


def test_an_unreadable_config_json_is_one_line(tiny_run: Path):
    run_dir = tiny_run
    config = RunPaths(run_dir).config
    config.chmod(0)
    try:
        for argv in (["evaluate", run_dir, "--episodes", 2], ["train", "--resume", run_dir]):
            out = subprocess.run(
                [*_without_permission_bypass(), *STP, *map(str, argv)],
                capture_output=True,
                text=True,
                timeout=120,
                env={**os.environ, "OMP_NUM_THREADS": "1"},
            )
            assert out.returncode == 2, out.stderr
            line = _last_line(out.stderr)
            assert line.startswith(f"stp: error: {config}: Permission denied"), out.stderr
            assert "fix its permissions" in line and "Traceback" not in out.stderr
    finally:
        config.chmod(0o644)


# --- lost and corrupt checkpoints ---------------------------------------------------------


def test_resume_without_last_pt_starts_from_the_newest_periodic_checkpoint(tiny_run: Path, capsys):
    run_dir = tiny_run  # checkpoints at 10, 20, 30
    paths = RunPaths(run_dir)
    paths.last.unlink()
    paths.periodic(30).unlink()
    main(["train", "--resume", str(run_dir)])
    err = capsys.readouterr().err
    assert f"{paths.last} is missing or unreadable; resuming from step_00000020.pt (step 20)" in err
    assert load_run(run_dir).step == 30
    # A corrupt last.pt is passed over the same way.
    paths.last.write_bytes(b"torn")
    main(["train", "--resume", str(run_dir), "--steps", "40"])
    assert "resuming from step_00000030.pt (step 30)" in capsys.readouterr().err
    assert load_run(run_dir).step == 40


def test_resume_with_no_checkpoint_left_is_refused_not_restarted(tiny_run: Path, capsys):
    run_dir = tiny_run
    paths = RunPaths(run_dir)
    log = paths.log_csv.read_text()
    for path in paths.checkpoints()[1:]:
        path.unlink()
    paths.last.write_bytes(b"torn")
    err = one_line_error(["train", "--resume", str(run_dir)], capsys)
    assert str(run_dir) in err and "last.pt" in err and "unreadable" in err
    paths.last.unlink()
    err = one_line_error(["train", "--resume", str(run_dir)], capsys)
    assert "holds no checkpoint to resume from" in err
    assert paths.log_csv.read_text() == log  # nothing was overwritten


def test_a_new_run_never_overwrites_periodic_checkpoints(tiny_run: Path, capsys):
    run_dir = tiny_run
    paths = RunPaths(run_dir)
    paths.last.unlink()
    before = paths.periodic(10).read_bytes()
    argv = ["train", "maze2d-umaze", "--run-dir", str(run_dir)]
    err = one_line_error(argv, capsys)
    assert "already holds a run" in err and "--resume" in err
    assert paths.periodic(10).read_bytes() == before


def test_a_torn_log_line_is_dropped_on_resume(tiny_run: Path):
    run_dir = tiny_run
    paths = RunPaths(run_dir)
    with paths.log_csv.open("a") as log:
        log.write("garbage line\n35,0.1")  # an edit and a row torn by a crash
    main(["train", "--resume", str(run_dir), "--steps", "40"])
    rows = paths.log_csv.read_text().splitlines()
    assert rows[0].startswith("step,")
    assert [int(r.split(",")[0]) for r in rows[1:]] == [5, 10, 15, 20, 25, 30, 35, 40]


# --- Ctrl-C --------------------------------------------------------------------------------


def test_ctrl_c_during_training_says_how_to_resume(tiny_data_dir: Path, tmp_path: Path):
    run = tmp_path / "run"
    argv = [*STP, *map(str, _train_argv(tiny_data_dir, run, 100_000))]
    process = subprocess.Popen(
        argv,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        # A job started in the background by a shell inherits SIGINT ignored; Ctrl-C is not.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not RunPaths(run).last.exists():  # wait for the first checkpoint, not a sleep
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130
    lines = err.replace("\r", "\n").splitlines()  # a progress bar may close after it
    assert f"stp: interrupted; continue it with `stp train --resume {run}`" in lines, err


# --- values no option should take ---------------------------------------------------------


@pytest.mark.parametrize(
    ("option", "value", "needed"),
    [
        ("--lr", "inf", "--lr finite and > 0"),
        ("--id-lr", "0", "--id-lr finite and > 0"),
        ("--id-batch-size", "0", "--id-batch-size >= 1"),
        ("--grad-clip", "nan", "--grad-clip finite and > 0"),
        ("--ema-decay", "5", "--ema-decay in (0, 1)"),
        ("--weight-decay", "-1", "--weight-decay finite and >= 0"),
        ("--seed", "-1", "--seed in [0, 2^32)"),
        ("--seed", str(2**70), "--seed in [0, 2^32)"),
        ("--data.num-transitions", "-5", "--data.num-transitions >= 1"),
        ("--objective.return-weight", "-1", "--objective.return-weight finite and >= 0"),
    ],
)
def test_numeric_options_out_of_range_are_one_line(
    option: str, value: str, needed: str, tmp_path: Path, capsys
):
    err = one_line_error(["train", "maze2d-umaze", option, value], capsys)
    assert err == f"stp: error: invalid option: need {needed}"


def test_evaluate_with_a_negative_seed(tiny_run: Path, capsys):
    run_dir = tiny_run
    err = one_line_error(["evaluate", str(run_dir), "--seed", "-1", "--episodes", "2"], capsys)
    assert "--seed in [0, 2^32 - episodes]" in err


def test_huge_num_transitions_are_refused_before_allocation(tmp_path: Path, capsys):
    argv = ["data", "generate", "maze2d-umaze", "--num-transitions", str(10**12)]
    err = one_line_error([*argv, "--data-dir", str(tmp_path)], capsys)
    assert "of memory" in err and "ask for fewer" in err


# --- data the loaders cannot use ------------------------------------------------------------


def _arrays(n: int = 50) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "observations": rng.normal(size=(n, 4)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, 2)).astype(np.float32),
        "rewards": np.zeros(n, np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": np.zeros(n, bool),
    }


@pytest.mark.parametrize(
    ("key", "value", "says"),
    [
        ("observations", np.array([[b"a", b"b"]] * 50), "holds |S1 values"),
        ("rewards", np.array([b"1"] * 50), "holds |S1 values"),
        ("observations", np.zeros((50, 2), dtype=[("x", "f4"), ("y", "f4")]), "real numbers"),
        ("observations", np.float32(3.0), "has shape ()"),
        ("actions", np.zeros((50, 2), np.complex64), "holds complex64 values"),
        ("rewards", np.zeros((50, 3), np.float32), "has shape (50, 3)"),
    ],
)
def test_unusable_arrays_are_refused_naming_the_key(tmp_path: Path, key: str, value, says: str):
    arrays = _arrays()
    arrays[key] = value
    path = tmp_path / "odd.hdf5"
    with h5py.File(path, "w") as f:  # written as a user's own tool would, scalars included
        for name, array in arrays.items():
            f.create_dataset(name, data=array)
    with pytest.raises(DatasetError) as error:
        load_d4rl(path)
    message = str(error.value)
    assert message.startswith(f"{path}: '{key}' ") and says in message, message
    assert "\n" not in message


def test_a_corrupt_hdf5_file_is_one_line_naming_it(tmp_path: Path):
    good = write_d4rl(tmp_path / "good.hdf5", _arrays())
    torn = tmp_path / "torn.hdf5"
    torn.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    noise = tmp_path / "noise.hdf5"
    noise.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 8)
    for path in (torn, noise):
        with pytest.raises(DatasetError, match="not a readable HDF5 file") as error:
            load_d4rl(path)
        assert str(error.value).startswith(str(path)) and "\n" not in str(error.value)
    with h5py.File(good, "r") as f:  # the good one is untouched
        assert f["observations"].shape == (50, 4)


# --- output ----------------------------------------------------------------------------------


def test_commands_start_without_third_party_notices():
    out = subprocess.run([*STP, "tasks"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stderr == "", out.stderr


def test_the_checkpoint_size_estimate_is_not_below_the_file(tiny_run: Path):
    from stp.runs.checkpoint import checkpoint_bytes

    run_dir = tiny_run
    actual = RunPaths(run_dir).last.stat().st_size
    estimate = checkpoint_bytes(load_run(run_dir).networks)
    assert actual <= estimate <= 2 * actual, (actual, estimate)
