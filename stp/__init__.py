"""Shortcut Trajectory Planning (STP) for offline reinforcement learning."""

from __future__ import annotations

import contextlib
import os
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from stp.planning.policy import STPPolicy

__version__ = "0.1.0"

# gymnasium-robotics prints a note on import about its dense Adroit rewards (changed in its
# 1.2.1), so every command began with it, Adroit or not. Farama's notice table is emptied
# for that package before it is imported; stp/tasks.py says it once when an Adroit
# environment is made.
with contextlib.suppress(ImportError):
    from farama_notifications import notifications as _notifications

    _notifications.pop("gymnasium_robotics", None)


# Videos render with MuJoCo, which picks its OpenGL backend once, when gymnasium first
# imports it: EGL (headless) unless the user chose one or has a display.
if "MUJOCO_GL" not in os.environ and not (
    os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
):
    os.environ["MUJOCO_GL"] = "egl"


def load_policy(run_dir: str | os.PathLike[str], **options: Any) -> STPPolicy:
    """A trained run as a policy: `policy.reset()`, `policy.act(obs)`, `policy.last_plan`
    (stp.planning.policy.load_policy, whose options it takes)."""
    from stp.planning.policy import load_policy as load

    return load(run_dir, **options)
