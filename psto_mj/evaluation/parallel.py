"""Bulk episodes: a per-process cache of environments and an ordered map over worker processes.

The evaluation grid, the warm start's demonstrations and the predictor's training data all run
many independent episodes. Building a composer environment costs tens of milliseconds (an MJCF
compile), so each process keeps the few it used last (:class:`EnvCache`), and :func:`map_jobs`
spreads jobs over "spawn" processes (a fresh interpreter is the safe choice with MuJoCo, numba
and GL state), yielding results in job order whatever finishes first.
"""

from __future__ import annotations

import multiprocessing as mp
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from typing import Any, TypeVar

J = TypeVar("J")
R = TypeVar("R")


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
    workers: int,
    initializer: Callable[[], None] | None = single_threaded_torch,
    ordered: bool = True,
) -> Iterator[R]:
    """``fn`` over ``jobs``: in this process for ``workers <= 1``, else in that many processes.

    Results come in job order when ``ordered`` (else as they finish, for progress bars over
    results the caller sorts itself). ``fn`` must be a module-level function (it is pickled).
    """
    if workers <= 1 or len(jobs) <= 1:
        if initializer is not None:
            initializer()
        yield from map(fn, jobs)
        return
    with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer) as pool:
        results: Iterable[R] = pool.imap(fn, jobs) if ordered else pool.imap_unordered(fn, jobs)
        yield from results
