"""What the simulator and the log replay call once per control step: the shared-state estimator.

:class:`SharedStateEstimator` gives every pursuer its estimate of each teammate and of the
evader. On each step it broadcasts the pursuers' own states and evader observations over a
:class:`~psto_mj.comms.link.RadioLink`, fuses what the link delivers into a
:class:`~psto_mj.comms.tracking.TrackBank` (one Kalman track per (pursuer, subject)) and
extrapolates every track to "now". :meth:`SharedStateEstimator.fuse` does the same for messages
whose delivery a flight log recorded instead of the simulated link.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from psto_mj.comms.link import (
    COL_RECEIVER,
    COL_SENDER,
    COL_STAMP,
    COL_STATE,
    COL_SUBJECT,
    ROW_WIDTH,
    LinkConfig,
    RadioLink,
)
from psto_mj.comms.tracking import TrackBank, TrackerConfig
from psto_mj.validation import check_int

__all__ = ["SharedEstimate", "SharedStateEstimator"]


class SharedEstimate(NamedTuple):
    """Output of :meth:`SharedStateEstimator.step` at time t, for N pursuers.

    ``teammates[i, j]`` is pursuer i's estimate of pursuer j's (pos, vel) extrapolated to t, and
    ``teammates[i, i]`` is pursuer i's own state as given. Invalid entries (never heard of, or
    nothing accepted for ``max_age``) are zero; use the masks. Ages are t minus the stamp of the
    newest accepted measurement (inf if none, 0 on the diagonal).
    """

    teammates: np.ndarray  # (N, N, 6)
    teammates_valid: np.ndarray  # (N, N) bool, diagonal True
    teammates_age: np.ndarray  # (N, N) s
    evader: np.ndarray  # (N, 6): pursuer i's estimate of the evader
    evader_valid: np.ndarray  # (N,) bool
    evader_age: np.ndarray  # (N,) s


class SharedStateEstimator:
    """Per-pursuer estimates of teammates and evader through a :class:`RadioLink`.

    Node i of the link is pursuer i; subject N denotes the evader; track ``i * (N + 1) + j`` of
    :attr:`bank` is pursuer i's filter of subject j (the diagonal ones stay unused).

    Evader observations: a pursuer that observes the evader at t puts its own observation into
    its evader track at once (stamp t: onboard, no delay or loss) and broadcasts it. While it
    observes the evader it ignores evader relays delivered in the same step — they are other
    pursuers' older views of what it sees now — so only non-observers fuse relays. Link noise
    (``LinkConfig.position_noise`` / ``velocity_noise``) applies only to what is transmitted;
    the observation error itself is the caller's to put into ``evader_state``.
    """

    def __init__(
        self, num_pursuers: int, link_cfg: LinkConfig, tracker_cfg: TrackerConfig, rng: np.random.Generator
    ) -> None:
        check_int("SharedStateEstimator", "num_pursuers", num_pursuers, 1)
        self.link = RadioLink(num_pursuers, link_cfg, rng)
        self.num_pursuers = n = self.link.num_nodes
        self.bank = TrackBank(n * (n + 1), tracker_cfg)
        self._ideal = not link_cfg.enabled
        self._nodes = np.arange(n)
        self._evader_tracks = self._nodes * (n + 1) + n
        self._self_tracks = self._nodes * (n + 2)  # track (i, i): unused, overwritten with the own state
        self._payload = np.zeros((2 * n, ROW_WIDTH))  # link rows: own states, then evader observations
        self._payload[:n, COL_SENDER] = self._payload[:n, COL_SUBJECT] = self._nodes
        self._payload[n:, COL_SUBJECT] = n
        self._t = -np.inf

    def reset(self) -> None:
        """Start a new episode: empty link, no tracks (the rng is not reseeded)."""
        self.link.reset()
        self.bank.reset()
        self._t = -np.inf

    def step(
        self,
        t: float,
        own_states: ArrayLike,
        evader_state: ArrayLike | None = None,
        evader_observed: bool | ArrayLike = False,
    ) -> SharedEstimate:
        """Advance to time ``t`` (strictly increasing; once per control step) and estimate.

        ``own_states`` (N, 6): each pursuer's (pos, vel), all broadcast. ``evader_observed``: (N,)
        bool mask of the pursuers that observe the evader now; a scalar applies to all of them
        (True = everyone sees it directly and nothing goes through the link, so pass the mask to
        model relaying). ``evader_state``: (6,) or (N, 6) per-observer state, needed when any
        pursuer observes it. With ``LinkConfig(enabled=False)`` teammates are exact and the evader
        is exact while observed by anyone (then extrapolated at constant velocity).
        """
        t = float(t)
        if not t > self._t:  # also rejects NaN
            raise ValueError(f"SharedStateEstimator.step t must exceed the previous t={self._t!r}, got {t!r}")
        n = self.num_pursuers
        own = self._own_states(own_states)
        observed = np.asarray(evader_observed, dtype=bool)
        if observed.shape != (n,):
            if observed.ndim:
                raise ValueError(
                    f"SharedStateEstimator.step evader_observed must have shape () or ({n},), "
                    f"got {observed.shape}"
                )
            observed = np.full(n, bool(observed))
        k = np.count_nonzero(observed)
        # One payload row per message: own states, then the observers' evader observations, which
        # double as the observers' own (undelayed) measurement rows with receiver = observer.
        payload = self._payload[: n + k].copy()
        payload[:, COL_STAMP] = t
        payload[:n, COL_STATE] = own
        if k:
            if evader_state is None:
                raise ValueError(
                    "SharedStateEstimator.step evader_state must be given when evader_observed is set, "
                    "got None"
                )
            ev = np.asarray(evader_state, dtype=np.float64)
            if ev.shape == (n, 6):
                ev = ev[observed]
            elif ev.shape != (6,):
                raise ValueError(
                    f"SharedStateEstimator.step evader_state must have shape (6,) or ({n}, 6), got {ev.shape}"
                )
            payload[n:, COL_STATE] = ev
            if np.count_nonzero(np.isfinite(payload[n:, COL_STATE])) != 6 * k:
                raise ValueError(f"SharedStateEstimator.step evader_state must be finite, got {ev.tolist()}")
            payload[n:, COL_SENDER] = payload[n:, COL_RECEIVER] = self._nodes[observed]
        self._t = t
        self.link.transmit_rows(t, payload)

        rows = self.link.deliver_rows(t)
        if k:  # observers drop evader relays, then add their own observation (see class doc)
            relay_to_observer = (rows[:, COL_SUBJECT] == n) & observed[rows[:, COL_RECEIVER].astype(np.intp)]
            rows = np.concatenate([rows[~relay_to_observer], payload[n:]])
        if rows.shape[0]:
            ids = (rows[:, COL_RECEIVER] * (n + 1) + rows[:, COL_SUBJECT]).astype(np.intp)
            self._fuse(ids, rows[:, COL_STAMP], rows[:, COL_STATE])
        return self._estimate(t, own)

    def fuse(
        self,
        t: float,
        own_states: ArrayLike,
        receivers: ArrayLike,
        subjects: ArrayLike,
        stamps: ArrayLike,
        pos: ArrayLike,
        vel: ArrayLike,
    ) -> SharedEstimate:
        """Like :meth:`step`, for messages delivered by something other than the simulated link.

        The log replay calls this: a flight log says when each message arrived, so the caller
        delivers M messages at ``t`` itself, ``receivers`` (M,) pursuer ids, ``subjects`` (M,)
        pursuer ids or N for the evader, ``stamps`` (M,) when each state was valid, ``pos`` /
        ``vel`` (M, 3). They are fused in the given order exactly as :meth:`step` fuses link
        deliveries (exact states with ``LinkConfig(enabled=False)``, the Kalman filters otherwise)
        and the estimate is built the same way. Nothing is sent on :attr:`link`.
        """
        t = float(t)
        if not t > self._t:  # also rejects NaN
            raise ValueError(f"SharedStateEstimator.fuse t must exceed the previous t={self._t!r}, got {t!r}")
        n = self.num_pursuers
        own = self._own_states(own_states)
        recv = np.asarray(receivers, dtype=np.intp).reshape(-1)
        subj = np.asarray(subjects, dtype=np.intp).reshape(-1)
        if recv.shape != subj.shape:
            raise ValueError(
                f"SharedStateEstimator.fuse receivers and subjects must have the same length, "
                f"got shapes {recv.shape} and {subj.shape}"
            )
        if recv.size and (recv.min() < 0 or recv.max() >= n or subj.min() < 0 or subj.max() > n):
            raise ValueError(
                f"SharedStateEstimator.fuse receivers must lie in [0, {n - 1}] and subjects in [0, {n}], "
                f"got receivers {recv.tolist()} and subjects {subj.tolist()}"
            )
        ids, s, z = self.bank.check_measurements(recv * (n + 1) + subj, stamps, pos, vel)
        self._t = t
        if ids.shape[0]:
            self._fuse(ids, s, z)
        return self._estimate(t, own)

    def _own_states(self, own_states: ArrayLike) -> np.ndarray:
        n = self.num_pursuers
        own = np.asarray(own_states, dtype=np.float64)
        if own.shape != (n, 6):
            raise ValueError(f"own_states has shape {own.shape}; expected ({n}, 6)")
        if np.count_nonzero(np.isfinite(own)) != 6 * n:
            bad = np.flatnonzero(~np.isfinite(own).all(axis=1)).tolist()
            raise ValueError(f"own_states is not finite for pursuers {bad}")
        return own

    def _fuse(self, ids: np.ndarray, stamps: np.ndarray, states: np.ndarray) -> None:
        """The one fusion rule of delivered messages: exact for an ideal link, Kalman otherwise."""
        (self.bank.set_unchecked if self._ideal else self.bank.update_unchecked)(ids, stamps, states)

    def _estimate(self, t: float, own: np.ndarray) -> SharedEstimate:
        """Every track extrapolated to ``t``, own states on the diagonal, as a SharedEstimate."""
        n = self.num_pursuers
        x, age, valid = self.bank.extrapolate(t)
        x *= valid[:, None]  # invalid entries read 0 (x is finite: inputs are checked)
        self_rows = self._self_tracks
        x[self_rows] = own
        valid[self_rows] = True
        age[self_rows] = 0.0
        est, valid, age = x.reshape(n, n + 1, 6), valid.reshape(n, n + 1), age.reshape(n, n + 1)
        return SharedEstimate(est[:, :n], valid[:, :n], age[:, :n], est[:, n], valid[:, n], age[:, n])
