"""Typed state passed between the pursuit task, its perception and the tools that record it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DroneStates:
    """True state of every drone at one control step: N pursuers first, the evader last.

    Arrays are (N+1, .): ``pos`` world position (m), ``quat`` attitude (w, x, y, z), ``vel``
    world linear velocity (m/s), ``omega`` body angular velocity (rad/s). They are views of
    MuJoCo's state: copy them to keep a trajectory.
    """

    pos: np.ndarray
    quat: np.ndarray
    vel: np.ndarray
    omega: np.ndarray


@dataclass(frozen=True)
class Percept:
    """What the team perceives at one control step (N pursuers).

    ``psto`` (N, 2, rows, cols) float32; ``min_range`` (N,) nearest LiDAR return (inf: none);
    ``teammate_est`` (N, N, 6) each pursuer's estimate of every teammate's pos/vel (NaN where it
    has none); ``evader_est`` (N, 7) its evader estimate and a valid flag; ``evader_observed``
    (N,) line of sight to the evader; ``clouds`` the N sensor-frame point clouds;
    ``evader_prediction`` (N, horizon+1, 3) the predicted evader trajectory in the world frame;
    ``intent`` (N, D) float32 the predicted evader and teammate trajectories the PSTO's intent
    channel encodes, as a flat vector (:func:`psto_mj.perception.pipeline.intent_vector`; zeros
    with perception off, as the PSTO is).
    """

    psto: np.ndarray
    min_range: np.ndarray
    teammate_est: np.ndarray
    evader_est: np.ndarray
    evader_observed: np.ndarray
    clouds: list[np.ndarray]
    evader_prediction: np.ndarray
    intent: np.ndarray


OBSERVED_PERCEPT = ("psto", "teammate_est", "evader_est", "intent")
"""The :class:`Percept` fields that are observations of the task as they are."""
