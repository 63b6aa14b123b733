"""Bulk episodes: a per-process cache of environments and an ordered map over worker processes.

The evaluation grid, the warm start's demonstrations and the predictor's training data all run
many independent episodes. Building a composer environment costs tens of milliseconds (an MJCF
compile), so each process keeps the few it used last (:class:`EnvCache`), and :func:`map_jobs`
spreads jobs over "spawn" processes (a fresh interpreter is the safe choice with MuJoCo, numba
and GL state), yielding results in job order whatever finishes first. With a :class:`Backend`
of ``ray`` the same jobs run as Ray tasks on a cluster (:mod:`psto_mj.evaluation.cluster`).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from psto_mj.validation import check_choice

J = TypeVar("J")
R = TypeVar("R")

BACKENDS = ("local", "ray")
"""Where workers run: ``local`` processes of this machine, or ``ray`` tasks and actors."""


@dataclass(frozen=True)
class Backend:
    """Where worker processes run: ``local`` ("spawn" processes here) or ``ray`` (a cluster at
    ``address``, ``host:port`` or ``auto``; None: a local Ray instance started for the run)."""

    name: str = "local"
    address: str | None = None

    def __post_init__(self) -> None:
        check_choice("Backend", "name", self.name, BACKENDS)

    @property
    def is_ray(self) -> bool:
        return self.name == "ray"


LOCAL = Backend()


class EnvCache:
    """The ``size`` environments this process used last, keyed by what built them."""

    def __init__(self, size: int = 3) -> None:
        self.size = size
        self._envs: OrderedDict[Hashable, Any] = OrderedDict()

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The environment for ``key``, built by ``build()`` (evicting the oldest) if absent."""
        if key not in self._envs:
            if len(self._envs) >= self.size:
                self._envs.popitem(last=False)[1].close()
            self._envs[key] = build()
        self._envs.move_to_end(key)
        return self._envs[key]

    def clear(self) -> None:
        while self._envs:
            self._envs.popitem(last=False)[1].close()


def single_threaded_torch() -> None:
    """Worker initialiser: one process per core already, torch's own threads would oversubscribe."""
    try:
        import torch
    except ImportError:  # pragma: no cover (torch is a dependency)
        return
    torch.set_num_threads(1)


def map_jobs(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    workers: int | None,
    initializer: Callable[[], None] | None = single_threaded_torch,
    ordered: bool = True,
    backend: Backend = LOCAL,
) -> Iterator[R]:
    """``fn`` over ``jobs``: in this process for ``workers <= 1``, else in that many processes
    (None: one per core); on Ray, always as Ray tasks, at most ``workers`` at a time (None: the
    cluster's CPUs), jobs of a dead worker re-run.

    Results come in job order when ``ordered`` (else as they finish, for progress bars over
    results the caller sorts itself). ``fn`` must be a module-level function (it is pickled).
    """
    if backend.is_ray:
        from psto_mj.evaluation.cluster import ray_map

        yield from ray_map(fn, jobs, workers, initializer, ordered, backend.address)
        return
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers <= 1 or len(jobs) <= 1:
        if initializer is not None:
            initializer()
        yield from map(fn, jobs)
        return
    with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer) as pool:
        results: Iterable[R] = pool.imap(fn, jobs) if ordered else pool.imap_unordered(fn, jobs)
        yield from results
