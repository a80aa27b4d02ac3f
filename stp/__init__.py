"""Shortcut Trajectory Planning (STP) for offline reinforcement learning."""

import contextlib

__version__ = "0.1.0"

# gymnasium-robotics prints a note on import about its *Dense-v1 Adroit rewards, tasks stp
# does not use (its Adroit tasks are the sparse AdroitHand*-v1), so every command began
# with it. Farama's notice table is emptied for that package before it is imported.
with contextlib.suppress(ImportError):
    from farama_notifications import notifications as _notifications

    _notifications.pop("gymnasium_robotics", None)
