"""Videos of evaluation episodes: MuJoCo's own renderer, replaying recorded states.

The rollout keeps MuJoCo's qpos / qvel and the selected plan at every step of the first
episodes (`stp.envs.rollout.EpisodeRecording`); each is replayed here in a fresh
environment reset with the episode's seed (so goal markers sit where they sat), rendered
headless (EGL, or OSMesa with MUJOCO_GL=osmesa; see stp/__init__.py) and written as a GIF
with Pillow. On the mazes the camera looks down on the whole maze and the selected plan's
tokens are drawn as orange spheres; elsewhere it follows the robot.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
from PIL import Image

from stp.atomic import atomic_write
from stp.envs.rollout import EpisodeRecording
from stp.tasks import TaskSpec

WIDTH, HEIGHT = 320, 240
MAX_FRAMES = 250  # longer episodes show every k-th step
FRAME_SECONDS = 0.04  # 25 frames per second
PLAN_RGBA = np.array([1.0, 0.55, 0.0, 0.9], dtype=np.float32)
BACKEND_HINT = (
    "MuJoCo found no headless OpenGL backend; install EGL (Debian: apt install libegl1 "
    "libgl1-mesa-dri) or OSMesa (apt install libosmesa6, then set MUJOCO_GL=osmesa)"
)


class VideoError(ValueError):
    """A video cannot be rendered here (no OpenGL backend, or not a MuJoCo environment)."""


def check_video_support(env: gym.Env) -> None:
    """Refuse, before any rollout, an env that is not MuJoCo's or a machine with no backend."""
    model = getattr(env.unwrapped, "model", None)
    if not isinstance(model, mujoco.MjModel):
        raise VideoError(
            f"--video needs a MuJoCo environment; {env.unwrapped.__class__.__name__} is not one"
        )
    _renderer(model, 8, 8).close()


def _renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """MuJoCo's offscreen renderer; a machine without an OpenGL backend is one VideoError."""
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as error:  # each backend fails in its own way
        raise VideoError(f"{BACKEND_HINT} ({type(error).__name__}: {error})") from None


def video_bytes(videos: int) -> int:
    """A generous size of `videos` GIFs (MAX_FRAMES palette frames of WIDTH x HEIGHT)."""
    return videos * MAX_FRAMES * WIDTH * HEIGHT // 2


def write_videos(task: TaskSpec, recordings: list[EpisodeRecording], stem: Path) -> list[Path]:
    """One GIF per recording, `<stem>-episode<i>.gif`; returns the files written."""
    return [
        write_video(task, recording, stem.with_name(f"{stem.name}-episode{i}.gif"))
        for i, recording in enumerate(recordings)
    ]


def write_video(task: TaskSpec, recording: EpisodeRecording, out: Path) -> Path:
    frames = render_frames(task, recording)
    duration = int(1000 * FRAME_SECONDS)

    def save(tmp: Path) -> None:
        frames[0].save(
            tmp, format="GIF", save_all=True, append_images=frames[1:], duration=duration, loop=0
        )

    return atomic_write(out, save)


def render_frames(task: TaskSpec, recording: EpisodeRecording) -> list[Image.Image]:
    env = task.make_env()
    try:
        env.reset(seed=recording.seed)
        model, data = env.unwrapped.model, env.unwrapped.data  # type: ignore[attr-defined]
        renderer = _renderer(model, HEIGHT, WIDTH)
        camera = _camera(model, overhead=task.relative_xy)
        every = max(1, -(-len(recording.qpos) // MAX_FRAMES))
        frames = []
        for t in range(0, len(recording.qpos), every):
            data.qpos[:] = recording.qpos[t]
            data.qvel[:] = recording.qvel[t]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera)
            plan = recording.plans[t]
            if plan is not None and task.relative_xy:  # maze plans: x, y lead the state
                _draw_plan(renderer.scene, plan[:, :2], height=_plan_height(model))
            frames.append(Image.fromarray(renderer.render()))
        renderer.close()
        return frames
    finally:
        env.close()


def _camera(model: mujoco.MjModel, overhead: bool) -> mujoco.MjvCamera:
    camera = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, camera)
    if overhead:  # the whole maze from above
        camera.elevation, camera.azimuth = -90.0, 90.0
        camera.distance = 1.6 * model.stat.extent
    else:  # follow the robot's first body
        camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        camera.trackbodyid = 1
        camera.distance = 4.0
        camera.elevation = -15.0
    return camera


def _plan_height(model: mujoco.MjModel) -> float:
    """Spheres float just above the floor, below the walls' tops."""
    return 0.05 * float(model.stat.extent)


def _draw_plan(scene: mujoco.MjvScene, xy: np.ndarray, height: float) -> None:
    radius = max(0.03, 0.5 * height)
    for x, y in xy:
        if scene.ngeom >= scene.maxgeom:
            return
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom],
            mujoco.mjtGeom.mjGEOM_SPHERE,
            np.array([radius, 0.0, 0.0]),
            np.array([x, y, height]),
            np.eye(3).reshape(-1),
            PLAN_RGBA,
        )
        scene.ngeom += 1
