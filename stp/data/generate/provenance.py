"""What made a generated file, written into its attributes.

A seed makes the same file only under the same simulator and libraries: contact dynamics
amplify the last bits of floating point, so another MuJoCo (or NumPy, or torch for the
SAC policies) makes other data from the same seed. The versions say which.
"""

from __future__ import annotations

import json
from importlib.metadata import PackageNotFoundError, version
from typing import Any

# The packages whose arithmetic reaches a generated file's numbers.
GENERATOR_PACKAGES = (
    "stp",
    "mujoco",
    "numpy",
    "gymnasium",
    "gymnasium-robotics",
    "torch",
    "stable-baselines3",
)


def software_versions() -> dict[str, str | None]:
    """Each generator package's installed version (None where it is not installed)."""
    found: dict[str, str | None] = {}
    for package in GENERATOR_PACKAGES:
        try:
            found[package] = version(package)
        except PackageNotFoundError:
            found[package] = None
    return found


def generated_attrs(task: str, seed: int, generator: str, **extra: Any) -> dict[str, Any]:
    """A generated file's attributes: its task, seed and generator, the software versions
    that made it (JSON), and `extra`."""
    versions = json.dumps(software_versions(), sort_keys=True)
    return {"task": task, "seed": seed, "generator": generator, "versions": versions, **extra}
