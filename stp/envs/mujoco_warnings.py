"""MuJoCo's warnings, less the one Gymnasium's HalfCheetah model raises at every load.

Gymnasium's v5 `half_cheetah.xml` sets the compiler attribute `settotalmass`, which
MuJoCo deprecates; MuJoCo prints the deprecation each time the model compiles, which is
once per environment, so a 50-episode evaluation prints it 50 times, and nothing in it is
a user's to act on. Every other warning is still printed as MuJoCo prints it.
"""

from __future__ import annotations

import sys

import mujoco

GYMNASIUM_DEPRECATION = "compiler attribute 'settotalmass' is deprecated"


def print_warning(message: str) -> None:
    """MuJoCo's default warning output, without Gymnasium's model deprecation."""
    if not message.startswith(GYMNASIUM_DEPRECATION):
        print(f"WARNING: {message}", file=sys.stderr)


def drop_gymnasium_model_deprecation() -> None:
    """Install `print_warning` as MuJoCo's warning handler unless one is installed."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(print_warning)
