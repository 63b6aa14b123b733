"""The thread policy of training on a machine whose cores the simulation workers share."""

from __future__ import annotations

import os


def passive_openmp() -> None:
    """Let idle OpenMP threads sleep instead of spin (unless the caller chose a wait policy).

    Spinning learner threads steal the cores the simulation workers need. OpenMP reads the
    variable when it loads (with torch), so this must run before ``import torch`` to hold for this
    process; processes started afterwards (the simulation workers) inherit it either way.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
