"""Planar potential-field primitives shared by the evader and the heuristic pursuers.

Repulsion is the negative gradient of Khatib's potential U = 1/2 eta (1/rho - 1/rho0)^2:
F = eta (1/rho - 1/rho0) / rho^2 along the direction away from the obstacle, for rho < rho0.
All functions are vectorised numpy on (..., 2) arrays.
"""

from __future__ import annotations

import numpy as np

from psto_mj.geometry import rot90, unit

MIN_CLEARANCE = 0.05
"""Clearances are floored here so the field stays finite when a body touches an obstacle, m."""


def eta_for_unit_force(rho_unit: float, rho0: float) -> float:
    """Gain eta for which the repulsion magnitude is 1 at clearance ``rho_unit``."""
    return rho_unit**2 / (1.0 / rho_unit - 1.0 / rho0)


def repulsion(clearance: np.ndarray, away: np.ndarray, eta: float, rho0: float) -> np.ndarray:
    """Summed repulsion (2,) from obstacles at ``clearance`` (K,) in unit directions ``away`` (K, 2)."""
    rho = np.maximum(np.asarray(clearance, dtype=np.float64), MIN_CLEARANCE)
    mag = np.where(rho < rho0, eta * (1.0 / rho - 1.0 / rho0) / rho**2, 0.0)
    return (mag[:, None] * np.asarray(away, dtype=np.float64)).sum(axis=0) if len(mag) else np.zeros(2)


def wall_clearance(x: np.ndarray, radius: float, body_radius: float) -> tuple[float, np.ndarray]:
    """Clearance to the circular wall and the unit direction away from it (towards the centre)."""
    r = float(np.linalg.norm(x))
    away = -x / r if r > 1e-9 else np.zeros(2)
    return radius - r - body_radius, away


def box_clearance_dirs(x: np.ndarray, centers: np.ndarray, half: float, body_radius: float):
    """Clearances (K,) from point ``x`` to axis-aligned square boxes and unit directions away (K, 2)."""
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    nearest = np.clip(x[None, :], centers - half, centers + half)
    delta = x[None, :] - nearest
    dist = np.linalg.norm(delta, axis=-1)
    # Inside a box (dist 0) push out along the centre direction.
    away = np.where(dist[:, None] > 1e-9, delta / np.maximum(dist, 1e-9)[:, None], unit(x[None, :] - centers))
    return dist - body_radius, away


def tangent(f_rep: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Unit tangent to a repulsion (rotated by +-90 deg), on the side closer to ``reference``."""
    n = rot90(unit(f_rep))
    return n if float(np.dot(n, reference)) >= 0 else -n
