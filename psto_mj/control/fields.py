"""Planar potential-field primitives shared by the evader and the heuristic pursuers.

Repulsion is the negative gradient of Khatib's potential U = 1/2 eta (1/rho - 1/rho0)^2:
F = eta (1/rho - 1/rho0) / rho^2 along the direction away from the obstacle, for rho < rho0.
The functions are numba-compiled so that the evader's kernel can call them; from Python they
take and return numpy arrays like any function.
"""

from __future__ import annotations

import math

import numba
import numpy as np

MIN_CLEARANCE = 0.05
"""Clearances are floored here so the field stays finite when a body touches an obstacle, m."""


def eta_for_unit_force(rho_unit: float, rho0: float) -> float:
    """Gain eta for which the repulsion magnitude is 1 at clearance ``rho_unit``."""
    return rho_unit**2 / (1.0 / rho_unit - 1.0 / rho0)


@numba.njit(cache=True)
def repulsion(clearance: np.ndarray, away: np.ndarray, eta: float, rho0: float) -> np.ndarray:
    """Summed repulsion (2,) from obstacles at ``clearance`` (K,) in unit directions ``away`` (K, 2)."""
    out = np.zeros(2)
    for k in range(clearance.shape[0]):
        rho = max(clearance[k], MIN_CLEARANCE)
        if rho < rho0:
            mag = eta * (1.0 / rho - 1.0 / rho0) / (rho * rho)
            out[0] += mag * away[k, 0]
            out[1] += mag * away[k, 1]
    return out


@numba.njit(cache=True)
def wall_clearance(x: np.ndarray, radius: float, body_radius: float) -> tuple[float, np.ndarray]:
    """Clearance to the circular wall and the unit direction away from it (towards the centre)."""
    r = math.sqrt(x[0] * x[0] + x[1] * x[1])
    away = np.zeros(2)
    if r > 1e-9:
        away[0], away[1] = -x[0] / r, -x[1] / r
    return radius - r - body_radius, away


@numba.njit(cache=True)
def box_clearance_dirs(x: np.ndarray, centers: np.ndarray, half: float, body_radius: float):
    """Clearances (K,) from point ``x`` to axis-aligned square boxes (K, 2) and unit directions away (K, 2).

    Inside a box (distance 0) the push is along the direction from the box centre.
    """
    k_n = centers.shape[0]
    clear = np.empty(k_n)
    away = np.zeros((k_n, 2))
    for k in range(k_n):
        nx = min(max(x[0], centers[k, 0] - half), centers[k, 0] + half)
        ny = min(max(x[1], centers[k, 1] - half), centers[k, 1] + half)
        dx, dy = x[0] - nx, x[1] - ny
        dist = math.sqrt(dx * dx + dy * dy)
        if dist <= 1e-9:
            dx, dy = x[0] - centers[k, 0], x[1] - centers[k, 1]
            norm = math.sqrt(dx * dx + dy * dy)
            if norm > 1e-9:
                away[k, 0], away[k, 1] = dx / norm, dy / norm
        else:
            away[k, 0], away[k, 1] = dx / dist, dy / dist
        clear[k] = dist - body_radius
    return clear, away


@numba.njit(cache=True)
def arena_repulsion(
    x: np.ndarray,
    centers: np.ndarray,
    half: float,
    radius: float,
    eta: float,
    rho0: float,
    body_radius: float,
):
    """Summed repulsion (2,) on point ``x`` from the circular wall of ``radius`` and the square
    boxes (K, 2) of half side ``half``, and the least clearance to any of them."""
    clear_w, away_w = wall_clearance(x, radius, body_radius)
    clear_o, away_o = box_clearance_dirs(x, centers, half, body_radius)
    clear = np.empty(clear_o.shape[0] + 1)
    away = np.empty((clear_o.shape[0] + 1, 2))
    clear[0], away[0] = clear_w, away_w
    clear[1:], away[1:] = clear_o, away_o
    return repulsion(clear, away, eta, rho0), clear.min()


@numba.njit(cache=True)
def tangent(f_rep: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Unit tangent to a repulsion (rotated by +-90 deg), on the side closer to ``reference``."""
    norm = math.sqrt(f_rep[0] * f_rep[0] + f_rep[1] * f_rep[1])
    out = np.zeros(2)
    if norm > 1e-12:
        out[0], out[1] = -f_rep[1] / norm, f_rep[0] / norm
        if out[0] * reference[0] + out[1] * reference[1] < 0.0:
            out[0], out[1] = -out[0], -out[1]
    return out
