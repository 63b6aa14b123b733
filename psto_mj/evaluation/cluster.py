"""Ray, the optional engine behind ``--backend ray``: the import, a session, and jobs as Ray tasks.

Ray core only (tasks and actors; training stays on rsl-rl). :func:`session` connects to a
running cluster (``address``) or starts a local instance, and leaves an instance this process
already holds alone, so that a test, a notebook or a caller with its own ``ray.init`` settings
keeps it. :func:`ray_map` is :func:`psto_mj.evaluation.parallel.map_jobs` on Ray: the same jobs,
the same order of results; a job whose worker dies is re-run on another one (Ray's task retries),
so a lost worker costs time, never a result.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

J = TypeVar("J")
R = TypeVar("R")

RETRIES = 3
"""Times a job is re-run after its worker died (a killed process, a lost node) before the run fails."""
INSTALL_HINT = "pip install psto_mj[ray]"


def require_ray() -> Any:
    """The ``ray`` module, or an ImportError that says how to install it."""
    try:
        import ray
    except ImportError as err:
        raise ImportError(f"--backend ray needs Ray, an optional dependency: {INSTALL_HINT}") from err
    return ray


@contextlib.contextmanager
def session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, initialised for the ``with`` block: connected to ``address`` (``host:port`` of a
    cluster's head, or ``auto``) or, without one, a local instance of ``num_cpus`` CPUs (None:
    all cores), shut down on exit. An instance this process already holds is used as it is."""
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": num_cpus}
    try:
        ray.init(**kwargs, include_dashboard=False, logging_level=logging.WARNING)
    except ConnectionError as err:
        raise ConnectionError(f"could not connect to the Ray cluster at {address!r}: {err}") from err
    try:
        yield ray
    finally:
        ray.shutdown()


def cluster_cpus(ray: Any) -> int:
    """CPUs the connected cluster offers (at least 1)."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


_INITIALIZED: set[Callable[[], None]] = set()
"""Initialisers this worker process has run (a Ray worker runs many jobs)."""


def _call(fn: Callable[[J], R], initializer: Callable[[], None] | None, job: J) -> R:
    """One job in a Ray worker, after the worker's initialiser (once per process)."""
    if initializer is not None and initializer not in _INITIALIZED:
        initializer()
        _INITIALIZED.add(initializer)
    return fn(job)


def ray_map(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    workers: int | None,
    initializer: Callable[[], None] | None,
    ordered: bool,
    address: str | None,
) -> Iterator[R]:
    """``fn`` over ``jobs`` as Ray tasks, at most ``workers`` in flight (None: as many as the
    cluster has CPUs); results in job order when ``ordered``, else as they finish."""
    with session(address, workers) as ray:
        remote = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)(_call)
        # The worker's process title names the job's function (ray::_run_job), as ps shows it.
        remote = remote.options(name=getattr(fn, "__name__", "job"))
        fn_ref = ray.put(fn)
        limit = workers if workers is not None else cluster_cpus(ray)
        pending: dict[Any, int] = {}
        done: dict[int, R] = {}
        next_job, next_out = 0, 0
        while next_out < len(jobs):
            while next_job < len(jobs) and len(pending) < limit:
                pending[remote.remote(fn_ref, initializer, jobs[next_job])] = next_job
                next_job += 1
            ready, _ = ray.wait(list(pending), num_returns=1)
            index = pending.pop(ready[0])
            result = ray.get(ready[0])  # a job's own exception is raised here, as in a local run
            if not ordered:
                next_out += 1
                yield result
                continue
            done[index] = result
            while next_out in done:
                yield done.pop(next_out)
                next_out += 1
