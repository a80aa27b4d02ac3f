"""Videos: a short GIF of a real evaluation, rendered headless by MuJoCo, with the plan drawn."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_errors import one_line_error
from PIL import Image

from stp.cli import main
from stp.evaluation.videos import PLAN_RGBA, VideoError, check_video_support
from stp.tasks import get_task


@pytest.fixture(scope="module")
def rendering() -> None:
    env = get_task("maze2d-umaze").make_env()
    try:
        check_video_support(env)
    except VideoError as error:
        pytest.skip(str(error))
    finally:
        env.close()


def _plan_pixels(frame: Image.Image) -> int:
    """Pixels of the plan spheres' orange (lit or shaded, within a tolerance)."""
    rgb = np.asarray(frame.convert("RGB")).astype(int)
    hue = rgb / np.maximum(rgb.max(axis=-1, keepdims=True), 1)
    target = PLAN_RGBA[:3] / PLAN_RGBA[:3].max()
    return int((np.abs(hue - target).max(axis=-1) < 0.12).sum())


def test_evaluate_writes_a_gif_of_the_first_episode(tiny_run: Path, rendering, capsys):
    run_dir = tiny_run
    main(["evaluate", str(run_dir), "--episodes", "2", "--parallel", "2", "--video", "1",
          "--candidates", "4"])  # fmt: skip
    [gif] = (run_dir / "eval").glob("*.gif")
    assert gif.name.endswith("-n2-seed0-episode0.gif")
    video = Image.open(gif)
    assert video.size == (320, 240) and video.n_frames >= 100  # 300 steps, every 2nd
    frames = []
    for i in (0, video.n_frames // 2, video.n_frames - 1):
        video.seek(i)
        frames.append(video.convert("RGB"))
    assert not np.array_equal(np.asarray(frames[0]), np.asarray(frames[1]))  # it moves
    assert _plan_pixels(frames[0]) > 20  # the selected plan is drawn
    assert _plan_pixels(frames[-1]) == 0  # the state after the last action: no plan


def test_more_videos_than_one_batch_is_refused(tiny_run: Path, rendering, capsys):
    run_dir = tiny_run
    argv = ["evaluate", str(run_dir), "--episodes", "4", "--parallel", "2", "--video", "3"]
    assert "need --video <= --parallel and --episodes (2)" in one_line_error(argv, capsys)
    assert not (run_dir / "eval").exists() or not list((run_dir / "eval").iterdir())


def test_no_rendering_backend_is_one_line_before_the_rollouts(tiny_run: Path):
    run_dir = tiny_run
    out = subprocess.run(
        [sys.executable, "-m", "stp", "evaluate", str(run_dir), "--episodes", "2", "--video", "1"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "MUJOCO_GL": "osmesa", "OMP_NUM_THREADS": "1"},
    )
    if out.returncode == 0:
        pytest.skip("OSMesa is installed here, so no backend is missing")
    assert out.returncode == 2, out.stderr
    line = out.stderr.strip().splitlines()[-1]
    assert line.startswith("stp: error: MuJoCo found no headless OpenGL backend; install EGL")
    assert "evaluate maze2d-umaze" not in out.stderr  # failed before the progress bar
    assert not list(Path(run_dir, "eval").glob("*"))
