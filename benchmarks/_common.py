"""Shared bits of the benchmark scripts: where results go and how tables print."""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from stp.evaluation.scores import standard_error

OUT = Path(__file__).parent / "out"


def over_seeds(values: list[float]) -> tuple[float, float | None]:
    """Mean over training seeds of their scores, and its standard error (None for one)."""
    mean = float(np.mean(values))
    return mean, standard_error(np.asarray(values)) if len(values) > 1 else None


def machine() -> dict:
    return {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cpu": platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
    }


def matmul_flops(size: int = 1024, repeats: int = 20) -> float:
    """This machine's fp32 matmul FLOP/s at torch's current thread count: the yardstick."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    tick = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * size**3 * repeats / (time.perf_counter() - tick)


def save(name: str, rows: list[dict], **extra: object) -> Path:
    """Write rows (and any run-wide measurements in `extra`) to out/<name>.json."""
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{name}.json"
    payload = {"machine": machine(), **extra, "rows": rows}
    path.write_text(json.dumps(payload, indent=2) + "\n")
    return path


def table(rows: list[dict]) -> str:
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys)]
    for row in rows:
        cells = [
            "n/a" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)
            for v in row.values()
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
