"""The colours of pursuers and evader, shared by the MuJoCo liveries, videos and rerun recordings."""

from __future__ import annotations

PURSUER_RGBA = (
    (0.15, 0.45, 0.95, 1.0),
    (0.1, 0.75, 0.85, 1.0),
    (0.45, 0.35, 0.95, 1.0),
    (0.2, 0.6, 0.4, 1.0),
)
"""Pursuer ``i`` wears ``PURSUER_RGBA[i]`` (blues and a green)."""
EVADER_RGBA = (0.98, 0.55, 0.1, 1.0)
"""The evader is orange."""


def rgb8(rgba: tuple[float, ...]) -> tuple[int, int, int]:
    """An RGBA colour in [0, 1] as 8-bit RGB."""
    return tuple(round(255 * c) for c in rgba[:3])  # type: ignore[return-value]
