"""Running independent jobs on a Ray cluster (``--executor ray``): the simulator's trials, the sweep's columns.

One place connects to the cluster and streams results back as jobs finish, so ``simulate`` and
``sweep`` share it. ``address`` is a running cluster's (``ray start --head`` prints it; "auto"
finds one started on this machine); without one a local cluster is started with ``num_cpus``
CPUs and stopped again when the work is done. Ray is an optional extra
(``pip install graspstate[cluster]``; pinned in requirements.txt so the tests exercise it).
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Callable, Iterable, Iterator

EXECUTORS = ("local", "ray")


def import_ray():
    """The ``ray`` module, or one clear error saying how to get it."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("--executor ray needs the 'ray' package: pip install 'graspstate[cluster]' "
                           "(or pip install -r requirements.txt)") from None
    return ray


@contextmanager
def connected(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, connected to ``address`` (or a fresh local cluster); a connection made here is closed here."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    try:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    except ConnectionError as err:
        raise RuntimeError(f"--address {address}: no Ray cluster answers there ({err})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def ray_map(fn: Callable[[Any], Any], jobs: Iterable[Any], *, num_cpus: float = 1, num_gpus: float = 0,
            address: str | None = None, local_cpus: int | None = None) -> Iterator[Any]:
    """Yield ``fn(job)`` for every job as the cluster finishes them (any order).

    Each job is one Ray task asking for ``num_cpus`` CPUs and ``num_gpus`` GPUs, so the cluster
    places it on a worker that has them. ``local_cpus`` sizes the local cluster started when no
    ``address`` is given (and none is connected yet).
    """
    jobs = list(jobs)
    if not jobs:
        return
    with connected(address, local_cpus) as ray:
        task = ray.remote(num_cpus=num_cpus, num_gpus=num_gpus, max_retries=0)(fn)
        pending = [task.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
