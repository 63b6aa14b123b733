"""The left-right reflection of a pursuer's observation and command.

Reflecting the world in a vertical plane (world y -> -y, M = diag(1, -1, 1)) maps every pursuit
episode to another one just as likely: the circular arena, the obstacle layouts, the noise and the
evader's rules have no handedness. In a pursuer's own frames the reflection is y -> -y as well (a
body-frame point p = R^T (q - o) becomes M R^T M M (q - o) = M p), so a pursuer's observation of
the reflected world follows from its observation of this one:

- the PSTO grid: azimuth phi -> -phi, which maps column h to column ``mirror_columns(cfg)[h]``
  (cols - 1 - h for the default grid, whose columns start at -180 degrees); rows are unchanged;
- proprioception (:func:`~psto_mj.perception.pipeline.proprio_vector`): the attitude R -> M R M,
  whose quaternion is (w, -x, y, -z); body velocity (vx, -vy, vz); body rates, a pseudovector,
  (-wx, wy, -wz); the previous command (vx, -vy);
- a planar command (vx, vy) -> (vx, -vy).

A policy that is right in one world should be right in its reflection. A learned one is so only
approximately, and the average of a policy and its reflection is exactly left-right symmetric.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from psto_mj.perception.psto import PSTOConfig

__all__ = ["mirror_columns", "plain_rows", "reflect_commands", "reflect_proprio", "reflect_psto"]

PROPRIO_SIGNS = np.array([1, -1, 1, -1, 1, -1, 1, -1, 1, -1, 1, -1], dtype=np.float32)
"""Per-entry sign of the reflection of the 12-d proprioceptive vector: quaternion (w, x, y, z),
body velocity, body rates, previous command."""


def mirror_columns(cfg: PSTOConfig) -> np.ndarray:
    """Column index (cols,) of each PSTO column's reflection (azimuth phi -> -phi).

    Raises ValueError for a grid whose column centres are not symmetric about 0 degrees (the first
    column must start at a whole multiple of half a bin)."""
    halves = 2.0 * cfg.azim_min_deg / cfg.d_azim_deg
    if abs(halves - round(halves)) > 1e-9:
        raise ValueError(
            f"a PSTO grid starting at {cfg.azim_min_deg} degrees with {cfg.d_azim_deg}-degree columns "
            "has no left-right reflection; start it at a multiple of half a column (e.g. -180)"
        )
    # centre(h) = azim_min + d (h + 1/2); -centre(h) = centre(j) mod 360 gives j = -h - 1 - halves.
    return (-np.arange(cfg.cols) - 1 - round(halves)) % cfg.cols


def reflect_psto(psto: np.ndarray, cfg: PSTOConfig) -> np.ndarray:
    """PSTO observations (..., 2, rows, cols) of the reflected world."""
    return np.ascontiguousarray(np.asarray(psto)[..., mirror_columns(cfg)])


def reflect_proprio(proprio: np.ndarray) -> np.ndarray:
    """Proprioceptive vectors (..., 12) of the reflected world."""
    proprio = np.asarray(proprio)
    if proprio.shape[-1:] != (12,):
        raise ValueError(f"proprioception has 12 entries a pursuer, got shape {proprio.shape}")
    return proprio * PROPRIO_SIGNS.astype(proprio.dtype)


def reflect_commands(commands: np.ndarray) -> np.ndarray:
    """Planar velocity commands (..., 2) of the reflected world."""
    commands = np.asarray(commands)
    if commands.shape[-1:] != (2,):
        raise ValueError(f"planar commands have 2 entries, got shape {commands.shape}")
    return commands * np.array([1, -1], dtype=commands.dtype)


def plain_rows(both: Any) -> Any:
    """The first N of 2N rows a reflection average stacks as [plain rows; reflected rows] (numpy
    or torch): a reshape, not a slice by length, so that an ONNX trace keeps the batch dynamic."""
    return both.reshape(2, -1, *both.shape[1:])[0]
