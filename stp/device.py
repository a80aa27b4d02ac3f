"""`--device`: which accelerator a command runs on. A runtime choice, never part of a run.

The device is not saved in a run's config, so a run trained on one device resumes and
evaluates on another; checkpoints are read onto the CPU and then moved (see
`runs/checkpoint.py`). Under torchrun every rank takes its own GPU, cuda:LOCAL_RANK.
"""

from __future__ import annotations

import torch

DEVICE_CHOICES = "auto, cpu, cuda, cuda:N or mps"


class DeviceError(ValueError):
    """The device asked for is not on this machine (or not a device name)."""


def resolve_device(
    name: str | torch.device = "auto", local_rank: int | None = None
) -> torch.device:
    """`name` ("auto", "cpu", "cuda", "cuda:N", "mps") -> a device that exists here.

    "auto" is CUDA when torch sees a GPU, else the CPU. `local_rank` (a torchrun worker's)
    turns "auto" and "cuda" into cuda:LOCAL_RANK, so the ranks of one machine share none.
    """
    text = str(name).strip().lower()
    if text == "auto":
        text = "cuda" if torch.cuda.is_available() else "cpu"
    if text == "cpu":
        return torch.device("cpu")
    if text == "mps":
        if not torch.backends.mps.is_available():
            raise DeviceError(
                "--device mps: this machine has no usable Apple GPU; use --device cpu"
            )
        return torch.device("mps")
    if text == "cuda" or text.startswith("cuda:"):
        return _cuda_device(text, local_rank)
    raise DeviceError(f"unknown --device {name!r}; use {DEVICE_CHOICES}")


def _cuda_device(text: str, local_rank: int | None) -> torch.device:
    if not torch.cuda.is_available():
        build = f"built for CUDA {torch.version.cuda}" if torch.version.cuda else "a CPU-only build"
        raise DeviceError(
            f"--device {text}: torch sees no CUDA GPU here (torch {torch.__version__}, {build}); "
            "use --device cpu, or install a CUDA build of torch on a machine with a GPU"
        )
    count = torch.cuda.device_count()
    if text == "cuda":
        index = local_rank or 0
    else:
        if local_rank is not None:
            raise DeviceError(
                f"--device {text} under torchrun would put every rank on one GPU; pass "
                "--device cuda (each rank takes cuda:LOCAL_RANK) and choose GPUs with "
                "CUDA_VISIBLE_DEVICES"
            )
        suffix = text.removeprefix("cuda:")
        if not suffix.isdigit():
            raise DeviceError(f"unknown --device {text!r}; use {DEVICE_CHOICES}")
        index = int(suffix)
    if index >= count:
        raise DeviceError(
            f"--device {text}: GPU {index} does not exist, torch sees {count} "
            f"(cuda:0..cuda:{count - 1}); pick one of those or check CUDA_VISIBLE_DEVICES"
        )
    return torch.device("cuda", index)


def check_bf16(bf16: bool, device: torch.device) -> None:
    """bf16 autocast is offered on CUDA only: refused elsewhere rather than silently ignored."""
    if bf16 and device.type != "cuda":
        raise DeviceError(
            f"--bf16 is offered on CUDA GPUs only, not on {device.type} (bf16 autocast is "
            "neither tested nor usually faster there); drop --bf16, or pass --device cuda"
        )
