"""The shortcut model's velocity under torch.compile, with a clean fallback to eager.

Planning calls the DiT with the same shapes at every decision, so a compiled velocity
(inductor fuses the layer norms, modulations and activations around the matmuls) pays
back its one-time compile within an evaluation. Compiling needs a C++ compiler on CPU;
where it fails the first call says so in one line and the model runs eagerly.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import torch

from stp.planning.sampler import GroupedShortcut


class CompiledShortcut:
    """`condition` as the model's own, `velocity` compiled (shapes fixed per call site)."""

    def __init__(self, model: GroupedShortcut):
        self.model = model
        self.condition: Callable[..., torch.Tensor] = model.condition
        self._compiled: Callable[..., torch.Tensor] | None = torch.compile(
            model.velocity, dynamic=False
        )

    def velocity(self, x_t: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        if self._compiled is not None:
            try:
                return self._compiled(x_t, c)
            except Exception as error:  # no compiler, unsupported op or device
                first = str(error).strip().splitlines()[0] if str(error).strip() else ""
                print(
                    f"note: --compile failed ({type(error).__name__}: {first[:160]}); "
                    "planning runs eagerly",
                    file=sys.stderr,
                )
                self._compiled = None
        return self.model.velocity(x_t, c)
