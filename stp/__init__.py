"""Shortcut Trajectory Planning (STP) for offline reinforcement learning."""

import contextlib

__version__ = "0.1.0"

# gymnasium-robotics prints a note on import about its dense Adroit rewards (changed in its
# 1.2.1), so every command began with it, Adroit or not. Farama's notice table is emptied
# for that package before it is imported; stp/tasks.py says it once when an Adroit
# environment is made.
with contextlib.suppress(ImportError):
    from farama_notifications import notifications as _notifications

    _notifications.pop("gymnasium_robotics", None)
