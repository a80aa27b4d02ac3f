"""`--threads`: torch's CPU threads, by default as many as the cores other work leaves free.

torch's own default, one thread per core, is the fastest on an idle machine (measured on
this project's 2-core build machine, cpu preset: 2 threads train at 23.1 steps/s against
18.0 for 1 thread, and plan 50 environments in 692 ms against 1115). When other processes
or the virtual machine's host take CPU time, the threads wait on each other: beside two
spinning processes the same 2 threads train at 0.34 steps/s against 11.5 for 1
(`python benchmarks/threads.py --record [--load 2]`, benchmarks/RESULTS.md, "Speed").
So the default samples how busy the cores are for a quarter of a second (`/proc/stat`,
steal included) and takes one thread per free core; OMP_NUM_THREADS, where set, is the
user's choice and is kept. Results do not depend on the count: the cpu preset trains bit
for bit the same at 1 and 2 threads (tests/test_threads.py).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import torch

SAMPLE_SECONDS = 0.25
PROC_STAT = Path("/proc/stat")


def usable_cores() -> int:
    """Cores this process may run on (its affinity, e.g. under `taskset`)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _cpu_times() -> tuple[int, int] | None:
    """(busy, total) jiffies of all cores since boot; busy includes the host's steal."""
    try:
        fields = [int(x) for x in PROC_STAT.read_text().splitlines()[0].split()[1:9]]
    except (OSError, ValueError, IndexError):
        return None
    user, nice, system, _idle, _iowait, irq, softirq, steal = fields
    return user + nice + system + irq + softirq + steal, sum(fields)


def busy_cores(seconds: float = SAMPLE_SECONDS) -> float | None:
    """How many cores' worth of CPU time others used over `seconds` (None: unknown)."""
    first = _cpu_times()
    time.sleep(seconds)
    second = _cpu_times()
    if first is None or second is None or second[1] == first[1]:
        return None
    share = (second[0] - first[0]) / (second[1] - first[1])
    return share * (os.cpu_count() or 1)


def users_threads() -> int | None:
    """The count OMP_NUM_THREADS sets, where the user set one."""
    chosen = os.environ.get("OMP_NUM_THREADS", "").strip()
    return int(chosen) if chosen.isdigit() and int(chosen) >= 1 else None


def default_threads() -> int:
    """OMP_NUM_THREADS where the user set it, else one thread per core that neither other
    processes nor the host are using."""
    chosen = users_threads()
    if chosen is not None:
        return chosen
    cores = usable_cores()
    busy = busy_cores()
    if busy is None:
        return cores
    free = (os.cpu_count() or 1) - busy
    return max(1, min(cores, int(free + 0.5)))


def use_threads(threads: int | None) -> int:
    """Set torch's intra-op threads for this command (`None`: `default_threads`)."""
    if threads is not None and threads < 1:
        raise ValueError(f"invalid option: need --threads >= 1, got {threads}")
    count = default_threads() if threads is None else threads
    torch.set_num_threads(count)
    return count
