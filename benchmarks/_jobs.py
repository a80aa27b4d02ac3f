"""Where the benchmark harness runs its jobs: here, one after another, or as Ray tasks.

A job is a plain function and its arguments. `submit` hands back a handle: the result
itself with `LocalJobs` (the harness as it always ran), a Ray ObjectRef with `RayJobs`
(the optional extra, `pip install 'stp[ray]'`). A handle may be an argument of a later
job, which then waits for it: Ray resolves ObjectRefs passed as arguments before the task
starts. `gather` turns handles into results. Each Ray task declares what it needs
(`Needs`: CPUs, GPUs, fractions allowed), so Ray packs them onto the cluster's machines.

On a cluster every node must see the same --root (a shared file system): an evaluation
reads the run directory its training wrote, wherever that ran.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Needs:
    """What one job occupies while it runs."""

    cpus: float = 1.0
    gpus: float = 0.0


class LocalJobs:
    """Runs each job at once, in this process."""

    def submit(self, job: Callable[..., Any], *args: Any, needs: Needs = Needs()) -> Any:
        return job(*args)

    def gather(self, handles: Sequence[Any]) -> list[Any]:
        return list(handles)


class RayJobs:
    """One Ray task per job, on a local Ray instance or a running cluster.

    `address` is ray.init's: None starts a local instance (`init` options such as
    num_cpus apply), "auto" joins the cluster this machine belongs to.
    """

    def __init__(self, address: str | None = None, **init: Any):
        try:
            import ray
        except ImportError:
            raise SystemExit(
                "--ray needs Ray, the optional extra: pip install 'stp[ray]' (or pip install "
                "'ray>=2.9'); without --ray the sweep runs here, one job after another"
            ) from None
        self.ray = ray
        self.started_here = not ray.is_initialized()
        if self.started_here:
            ray.init(address=address, **init)
        self._remote: dict[tuple[Callable[..., Any], Needs], Any] = {}

    def submit(self, job: Callable[..., Any], *args: Any, needs: Needs = Needs()) -> Any:
        if (job, needs) not in self._remote:
            if job.__module__ != "__main__":
                # The benchmarks folder is no package the workers could import the job
                # from, so its modules travel with the task (as a script's own functions
                # do): the job's and the helpers it calls (_stp_runs, _common, ...).
                folder = Path(sys.modules[job.__module__].__file__ or "").parent
                for module in list(sys.modules.values()):
                    if Path(getattr(module, "__file__", None) or "/").parent == folder:
                        self.ray.cloudpickle.register_pickle_by_value(module)
            remote = self.ray.remote(num_cpus=needs.cpus, num_gpus=needs.gpus)
            self._remote[(job, needs)] = remote(job)
        return self._remote[(job, needs)].remote(*args)

    def gather(self, handles: Sequence[Any]) -> list[Any]:
        return self.ray.get(list(handles))

    def close(self) -> None:
        """Stop the local instance this started (a cluster it joined keeps running)."""
        if self.started_here:
            self.ray.shutdown()
