"""Pieces shared by the benchmark scripts (run as ``python benchmarks/bench_*.py``)."""

from __future__ import annotations

import numpy as np


def random_cloud(
    rng: np.random.Generator, n: int, elev_deg: tuple[float, float], nan_fraction: float = 0.0
) -> np.ndarray:
    """A LiDAR-like body-frame cloud (n, 3) float32: ranges 0.3-12 m, uniform azimuth, elevations in
    ``elev_deg``, and a ``nan_fraction`` of NaN points (driver drop-outs)."""
    r = rng.uniform(0.3, 12.0, n)
    az = rng.uniform(-np.pi, np.pi, n)
    el = np.radians(rng.uniform(*elev_deg, n))
    pts = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], axis=1)
    if nan_fraction > 0:
        pts[rng.random(n) < nan_fraction] = np.nan
    return pts.astype(np.float32)
