"""Fixtures shared across the suite: a local Ray instance and the Ray workers it runs."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def ray_instance() -> Iterator[object]:
    """One local Ray instance of 2 CPUs for a test module (it takes seconds to start); the code
    under test finds it initialised and uses it as it is."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    try:
        yield ray
    finally:
        ray.shutdown()


def _children() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(entry.name))
    return kids


@pytest.fixture
def ray_workers() -> Callable[[str], list[int]]:
    """``ray_workers(title)``: pids of this test process's Ray workers whose process title is
    ``title`` (Ray names a busy worker ``ray::<function>``); only descendants of this process,
    so a test kills nothing it did not start."""

    def find(title: str) -> list[int]:
        kids, found, stack = _children(), [], [os.getpid()]
        while stack:
            for pid in kids.get(stack.pop(), []):
                stack.append(pid)
                try:
                    cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode()
                except OSError:
                    continue
                if cmdline.strip() == title:
                    found.append(pid)
        return found

    return find
