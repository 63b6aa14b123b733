"""Lossy, delayed radio link between pursuers and the Kalman filters that compensate it.

Three layers, all pure numpy (+ filterpy for the model matrices), no MuJoCo:

- :mod:`~psto_mj.comms.link` — :class:`RadioLink` broadcasts state messages between nodes,
  losing or delaying each (message, receiver) pair independently (:class:`LinkConfig`).
- :mod:`~psto_mj.comms.tracking` — :class:`TrackBank`, a batch of constant-velocity Kalman
  filters, one per (receiver, subject), updated with vectorised numpy (:class:`TrackerConfig`).
- :mod:`~psto_mj.comms.estimator` — :class:`SharedStateEstimator`, what the simulator and the
  log replay call once per control step: broadcast over the link, fuse what it delivers into the
  track bank, extrapolate every track to "now" (:class:`SharedEstimate`).

The link and the track bank know nothing of each other; only the estimator uses both.
"""

from __future__ import annotations

from psto_mj.comms.estimator import SharedEstimate, SharedStateEstimator
from psto_mj.comms.link import LinkConfig, Messages, RadioLink
from psto_mj.comms.tracking import TrackBank, TrackerConfig

__all__ = [
    "LinkConfig",
    "Messages",
    "RadioLink",
    "SharedEstimate",
    "SharedStateEstimator",
    "TrackBank",
    "TrackerConfig",
]
