"""Lossy, delayed radio link between pursuers and the Kalman filters that compensate it (SPEC §5).

Three layers, all pure numpy (+ filterpy for the model matrices), no MuJoCo:

- :class:`RadioLink` — every node broadcasts state messages ``(stamp, pos, vel)`` about a *subject*
  (itself, or the evader it observes) to all other nodes. Each (message, receiver) pair is lost
  or delayed independently; a node transmits at most once per ``1 / send_rate_hz``.
- :class:`TrackBank` — a batch of constant-velocity Kalman filters, one per (receiver, subject),
  held as arrays and updated with vectorised numpy. ``filterpy.kalman.KalmanFilter`` driven with
  the same F, Q, H, R is the reference (``tests/test_comms.py`` checks x and P to 1e-9).
- :class:`SharedStateEstimator` — what the simulator and the log replay call once per control
  step: broadcast, deliver, filter, extrapolate to "now".

State convention (filterpy's ``order_by_dim=False``): ``x = [px, py, pz, vx, vy, vz]``,
``F = [[I, dt I], [0, I]]``, ``z = H x`` with ``H = I6`` (position and velocity are measured).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from filterpy.common import Q_discrete_white_noise
from numpy.typing import ArrayLike

__all__ = [
    "LinkConfig",
    "Messages",
    "RadioLink",
    "SharedEstimate",
    "SharedStateEstimator",
    "TrackBank",
    "TrackerConfig",
]


def _check(cls: str, name: str, value: object, ok: bool, allowed: str) -> None:
    if not ok:
        raise ValueError(f"{cls}.{name}={value!r} is invalid; allowed: {allowed}")


def _is_real(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _check_range(cls: str, name: str, value: object, lo: float, hi: float, lo_open: bool = False) -> None:
    """Raise ValueError naming ``cls.name`` unless ``value`` is a real number in [lo, hi] (or (lo, hi])."""
    bracket = "(" if lo_open else "["
    allowed = f"a number in {bracket}{lo}, {hi}]"
    ok = (
        _is_real(value) and not math.isnan(value) and (value > lo if lo_open else value >= lo) and value <= hi
    )
    _check(cls, name, value, ok, allowed)


@dataclass(frozen=True)
class LinkConfig:
    """Radio link model.

    Latency of each (message, receiver) pair is ``max(0, N(latency_mean, latency_jitter**2))``: a
    Gaussian *rectified* at 0, i.e. the probability mass below 0 is delivered instantly. For the
    defaults that is Phi(-2.5) = 0.6 % of messages and moves the mean by +0.04 ms. Negative draws
    are clipped rather than redrawn so that every message costs exactly one draw (cheap, and the
    random stream does not depend on the outcome).
    """

    latency_mean: float = 0.05  # s
    latency_jitter: float = 0.02  # s, std of the Gaussian before rectification
    loss: float = 0.05  # probability that one receiver misses one message, independent per pair
    send_rate_hz: float = 10.0  # a node transmits at most once per 1 / send_rate_hz (inf: every call)
    position_noise: float = 0.0  # m, std of Gaussian noise on each transmitted position (per axis)
    velocity_noise: float = 0.0  # m/s, likewise for velocity
    enabled: bool = True  # False: ideal link (no delay, loss, noise or throttling)

    def __post_init__(self) -> None:
        c = "LinkConfig"
        _check_range(c, "latency_mean", self.latency_mean, 0.0, 10.0)
        _check_range(c, "latency_jitter", self.latency_jitter, 0.0, 10.0)
        _check_range(c, "loss", self.loss, 0.0, 1.0)
        _check_range(c, "send_rate_hz", self.send_rate_hz, 0.0, math.inf, lo_open=True)
        _check_range(c, "position_noise", self.position_noise, 0.0, 100.0)
        _check_range(c, "velocity_noise", self.velocity_noise, 0.0, 100.0)
        _check(c, "enabled", self.enabled, isinstance(self.enabled, (bool, np.bool_)), "True or False")


@dataclass(frozen=True)
class TrackerConfig:
    """Constant-velocity Kalman filter settings shared by all tracks.

    Process noise is filterpy's discrete white-noise acceleration model: over a predict interval
    dt the acceleration is a constant with variance ``accel_std**2`` ((m/s^2)^2), giving per axis
    ``Q = accel_std**2 * [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]`` (``Q_discrete_white_noise(dim=2)``).
    Each measurement gap is predicted in one step, so Q is evaluated once per gap.
    """

    accel_std: float = 2.0  # m/s^2, typical unmodelled manoeuvre of a pursuit quadrotor
    position_std: float = 0.05  # m, measurement noise the filter assumes (per axis)
    velocity_std: float = 0.1  # m/s, likewise
    initial_position_std: float = 0.1  # m, std of a track right after its first measurement
    initial_velocity_std: float = 0.5  # m/s, likewise
    max_age: float = 1.0  # s without an accepted measurement after which a track is reported invalid

    def __post_init__(self) -> None:
        c = "TrackerConfig"
        _check_range(c, "accel_std", self.accel_std, 0.0, 1e3)
        # Strictly positive: R and P0 must keep the innovation covariance invertible.
        for name in ("position_std", "velocity_std", "initial_position_std", "initial_velocity_std"):
            _check_range(c, name, getattr(self, name), 0.0, 1e3, lo_open=True)
        _check_range(c, "max_age", self.max_age, 0.0, math.inf, lo_open=True)


# --------------------------------------------------------------------------------------------
# Radio link
# --------------------------------------------------------------------------------------------

# Column layout of the pending-message buffer: one float row per (message, receiver); the integer
# columns are exact in float64 and this keeps send/deliver to one concatenate and one split.
_ARR, _STAMP, _POS, _VEL, _RECV, _SEND, _SUBJ = 0, 1, slice(2, 5), slice(5, 8), 8, 9, 10
_NCOL = 11
_PERIOD_TOL = 1e-9  # s; 10 calls at t = k * 0.1 must not miss a 10 Hz slot to rounding


@dataclass(frozen=True, eq=False)
class Messages:
    """Messages delivered by :meth:`RadioLink.deliver`, one row per (message, receiver), in arrival order."""

    receiver: np.ndarray  # (M,) int
    sender: np.ndarray  # (M,) int
    subject: np.ndarray  # (M,) int, what the state is about (the link does not interpret it)
    stamp: np.ndarray  # (M,) s, time the state refers to (set by the sender)
    arrival: np.ndarray  # (M,) s, time it reached the receiver
    pos: np.ndarray  # (M, 3)
    vel: np.ndarray  # (M, 3)

    def __len__(self) -> int:
        return self.receiver.shape[0]


def _messages(rows: np.ndarray) -> Messages:
    ints = rows[:, _RECV:].astype(np.intp)
    return Messages(
        ints[:, 0], ints[:, 1], ints[:, 2], rows[:, _STAMP], rows[:, _ARR], rows[:, _POS], rows[:, _VEL]
    )


class RadioLink:
    """Broadcast link between ``num_nodes`` nodes; all randomness comes from ``rng``.

    A node's *transmission* is every message it hands to :meth:`send` at one instant ``t``; it
    happens only if ``t`` is at least ``1 / send_rate_hz`` after its previous transmission (so a
    5 Hz link driven at 10 Hz transmits every other call; a 7 Hz link driven at 10 Hz also every
    other call, i.e. 5 Hz — the throttle counts from the last transmission, not from a schedule).
    Each transmitted message goes to every other node; each receiver independently loses it with
    probability ``loss`` or gets it after its own latency. Position/velocity noise is drawn once
    per message (it is the sender's estimation error, the same for all receivers).
    """

    def __init__(self, num_nodes: int, cfg: LinkConfig, rng: np.random.Generator) -> None:
        if not isinstance(num_nodes, (int, np.integer)) or isinstance(num_nodes, bool) or num_nodes < 1:
            raise ValueError(f"RadioLink num_nodes={num_nodes!r} is invalid; allowed: an integer >= 1")
        if not isinstance(cfg, LinkConfig):
            raise TypeError(f"RadioLink cfg must be a LinkConfig, got {type(cfg).__name__}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"RadioLink rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.num_nodes = int(num_nodes)
        self.cfg = cfg
        self.rng = rng
        self._period = 1.0 / cfg.send_rate_hz
        self._noise = np.array([cfg.position_noise] * 3 + [cfg.velocity_noise] * 3)
        n = self.num_nodes
        # Row s lists the receivers of sender s (everyone else), so fan-out is one gather.
        self._receivers = np.array([[r for r in range(n) if r != s] for s in range(n)], dtype=np.intp)
        self.reset()

    def reset(self) -> None:
        """Drop every message in flight and forget transmission times (the rng is not reseeded)."""
        self._last_tx = np.full(self.num_nodes, -np.inf)
        self._pending = np.empty((0, _NCOL))
        self._now = -np.inf

    @property
    def num_pending(self) -> int:
        """(message, receiver) pairs sent but not yet delivered."""
        return self._pending.shape[0]

    def send(
        self,
        t: float,
        senders: ArrayLike,
        subjects: ArrayLike,
        pos: ArrayLike,
        vel: ArrayLike,
        stamps: ArrayLike | None = None,
    ) -> np.ndarray:
        """Offer K messages at time ``t``; returns a (K,) bool mask of those actually transmitted.

        ``senders``/``subjects`` are (K,) ints (or scalars), ``pos``/``vel`` (K, 3), ``stamps`` (K,)
        the time each state refers to (default ``t``). ``t`` must not decrease between calls.
        """
        t = float(t)
        senders = np.asarray(senders, dtype=np.intp).reshape(-1)
        k = senders.shape[0]
        subjects = np.broadcast_to(np.asarray(subjects, dtype=np.intp), (k,))
        stamps = np.broadcast_to(np.asarray(t if stamps is None else stamps, dtype=np.float64), (k,))
        states = np.concatenate([np.reshape(pos, (k, 3)), np.reshape(vel, (k, 3))], axis=1).astype(np.float64)
        if k and (senders.min() < 0 or senders.max() >= self.num_nodes):
            raise ValueError(f"RadioLink.send senders={senders.tolist()} outside [0, {self.num_nodes - 1}]")
        if k and subjects.min() < 0:
            raise ValueError(f"RadioLink.send subjects={subjects.tolist()} must be >= 0")
        if not (np.isfinite(states).all() and np.isfinite(stamps).all()):
            raise ValueError("RadioLink.send pos/vel/stamps are not finite")
        payload = np.empty((k, _NCOL))
        payload[:, _STAMP] = stamps
        payload[:, 2:8] = states
        payload[:, _SEND] = senders
        payload[:, _SUBJ] = subjects
        return self._transmit(t, payload, senders)

    def _transmit(self, t: float, payload: np.ndarray, senders: np.ndarray) -> np.ndarray:
        """Send the messages of ``payload`` (K, _NCOL; stamp, state, sender and subject columns
        filled, not modified) from ``senders`` (K,); returns the transmitted mask."""
        if not t >= self._now:  # also rejects NaN
            raise ValueError(f"RadioLink.send t={t!r} is earlier than a previous send at t={self._now!r}")
        self._now = t
        k = senders.shape[0]
        if k == 0:
            return np.zeros(0, dtype=bool)
        cfg = self.cfg
        if cfg.enabled:
            last = self._last_tx
            may = (t - last >= self._period - _PERIOD_TOL) | (last == t)  # per node
            sent = may[senders]
            if np.count_nonzero(sent) == k:  # count_nonzero: no Python-level wrapper, unlike .all()
                last[senders] = t
            else:
                senders = senders[sent]
                last[senders] = t
                payload = payload[sent]
            if cfg.position_noise > 0.0 or cfg.velocity_noise > 0.0:
                payload = payload.copy()
                payload[:, 2:8] += self.rng.standard_normal((payload.shape[0], 6)) * self._noise
        else:
            sent = np.ones(k, dtype=bool)
        rows = payload.repeat(self.num_nodes - 1, axis=0)
        rows[:, _RECV] = self._receivers.take(senders, axis=0).ravel()
        if cfg.enabled:
            m = rows.shape[0]
            # Draw loss and latency for every pair, lost or not, so the stream stays aligned.
            kept = self.rng.random(m) >= cfg.loss if cfg.loss > 0.0 else slice(None)
            latency = self.rng.standard_normal(m)
            latency *= cfg.latency_jitter
            latency += cfg.latency_mean
            np.maximum(latency, 0.0, out=latency)
            rows[:, _ARR] = latency + t
            rows = rows[kept]
        else:
            rows[:, _ARR] = t
        if rows.shape[0]:
            self._pending = np.concatenate([self._pending, rows]) if self._pending.shape[0] else rows
        return sent

    def deliver(self, t: float) -> Messages:
        """Remove and return every message that arrived at or before ``t``, sorted by arrival time
        (ties keep send order). Stamps are the senders' original ones."""
        return _messages(self._deliver(float(t)))

    def _deliver(self, t: float) -> np.ndarray:
        pend = self._pending
        if not pend.shape[0]:
            return pend
        due = pend[:, _ARR] <= t
        if not np.count_nonzero(due):
            return pend[:0]
        out = pend[due]
        self._pending = pend[~due]
        if out.shape[0] > 1:
            out = out[np.argsort(out[:, _ARR], kind="stable")]
        return out


# --------------------------------------------------------------------------------------------
# Batch of constant-velocity Kalman filters
# --------------------------------------------------------------------------------------------

# Per-axis Q of filterpy's model at dt = 1, var = 1: Q(dt) = var * _Q1 * dt**[[4, 3], [3, 2]],
# exact for any dt because every entry of Q_discrete_white_noise(dim=2) is that monomial in dt.
_Q1 = Q_discrete_white_noise(dim=2, dt=1.0, var=1.0)
_EYE3 = np.eye(3)
# Columns of a track's row in TrackBank's table: state x, its 2x2 covariance block, its time.
_X, _PP, _PV, _VV, _T = slice(0, 6), 6, 7, 8, 9
_NSTATE = 10


class TrackBank:
    """``num_tracks`` independent constant-velocity Kalman filters held as arrays.

    Public, read-only for callers: ``x`` (T, 6) states, ``P`` (T, 6, 6) covariances, ``stamp``
    (T,) time of each track's last accepted measurement (-inf before its first) and
    ``out_of_sequence`` (T,) discarded-measurement counts. ``x`` and ``stamp`` are views of one
    (T, 10) table, one row per track, so that a batch step is one gather and one scatter.

    The equations are filterpy's (predict ``x = F x``, ``P = F P F' + Q``; update with ``H = I6``,
    ``K = P S^-1``) evaluated in batch. F, Q, R and P0 act identically on x, y and z and never
    couple them, so every covariance is ``P2 ⊗ I3`` for one 2x2 (position, velocity) block per
    track: that block is what is stored (``P`` assembles the 6x6 view) and the batch step is a
    few dozen elementwise operations on (M,) arrays (a batched 6x6 ``np.linalg.inv`` alone costs
    ~13 µs per call here). ``tests/test_comms.py`` checks x and P against filterpy to 1e-9.
    """

    def __init__(self, num_tracks: int, cfg: TrackerConfig) -> None:
        if not isinstance(num_tracks, (int, np.integer)) or isinstance(num_tracks, bool) or num_tracks < 1:
            raise ValueError(f"TrackBank num_tracks={num_tracks!r} is invalid; allowed: an integer >= 1")
        if not isinstance(cfg, TrackerConfig):
            raise TypeError(f"TrackBank cfg must be a TrackerConfig, got {type(cfg).__name__}")
        self.num_tracks = int(num_tracks)
        self.cfg = cfg
        q = cfg.accel_std**2
        self._q_pp, self._q_pv, self._q_vv = q * _Q1[0, 0], q * _Q1[0, 1], q * _Q1[1, 1]
        self._rp, self._rv = cfg.position_std**2, cfg.velocity_std**2  # per-axis R = diag(rp, rv)
        self._post = np.array([self._rp, self._rv, self._rv])
        self._c0 = np.array([cfg.initial_position_std**2, 0.0, cfg.initial_velocity_std**2])
        self._s = np.zeros((self.num_tracks, _NSTATE))
        self._s[:, _T] = -np.inf
        self.x = self._s[:, _X]
        self.stamp = self._s[:, _T]
        self.x.flags.writeable = self.stamp.flags.writeable = False  # the filters own them
        self.out_of_sequence = np.zeros(self.num_tracks, dtype=np.int64)

    @staticmethod
    def _full(pp: ArrayLike, pv: ArrayLike, vv: ArrayLike) -> np.ndarray:
        p2 = np.stack([np.stack([pp, pv], -1), np.stack([pv, vv], -1)], -2)  # (..., 2, 2)
        return np.kron(p2, _EYE3)

    @property
    def P(self) -> np.ndarray:
        """Covariances (T, 6, 6) in filterpy's layout (a fresh array)."""
        return self._full(*self._s[:, _PP:_T].T)

    @property
    def R(self) -> np.ndarray:
        """Measurement covariance (6, 6) in filterpy's layout."""
        return self._full(self._rp, 0.0, self._rv)

    @property
    def P0(self) -> np.ndarray:
        """Covariance (6, 6) a track gets from its first measurement."""
        return self._full(*self._c0)

    def reset(self) -> None:
        """Forget every track."""
        self._s[:] = 0.0
        self._s[:, _T] = -np.inf
        self.out_of_sequence[:] = 0

    def _inputs(
        self, track_ids: ArrayLike, stamps: ArrayLike, pos: ArrayLike, vel: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ids = np.asarray(track_ids, dtype=np.intp).reshape(-1)
        m = ids.shape[0]
        s = np.asarray(stamps, dtype=np.float64).reshape(-1)
        if s.shape[0] != m:
            s = np.full(m, s[0]) if s.shape[0] == 1 else s.reshape(m)  # a scalar stamp, or a clear error
        z = np.concatenate([np.reshape(pos, (m, 3)), np.reshape(vel, (m, 3))], axis=1).astype(np.float64)
        if m and (ids.min() < 0 or ids.max() >= self.num_tracks):
            raise ValueError(f"TrackBank track_ids={ids.tolist()} outside [0, {self.num_tracks - 1}]")
        finite = np.isfinite(z).all(axis=1) & np.isfinite(s)
        if not finite.all():
            raise ValueError(f"TrackBank measurement for tracks {ids[~finite].tolist()} is not finite")
        return ids, s, z

    def update(self, track_ids: ArrayLike, stamps: ArrayLike, pos: ArrayLike, vel: ArrayLike) -> np.ndarray:
        """Fuse M measurements, processed in the given order; returns the (M,) accepted mask.

        ``track_ids`` (M,), ``stamps`` (M,) or scalar, ``pos``/``vel`` (M, 3). A track's first
        measurement initialises it (x = z, P = P0). Later ones stamped s >= the track's time are
        predicted to s and fused; older ones are out of sequence: discarded and counted in
        ``out_of_sequence``. Several measurements of one track in one call are applied in order.
        """
        return self._update(*self._inputs(track_ids, stamps, pos, vel))

    def _update(self, ids: np.ndarray, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        m = ids.shape[0]
        if m == 0:
            return np.zeros(0, dtype=bool)
        if not np.count_nonzero(np.bincount(ids) > 1):  # the common case: one batch of distinct tracks
            return self._update_distinct(ids, s, z)
        # rank[k] = how many earlier measurements in this call hit the same track; rank r is a
        # batch of distinct tracks, and rounds r = 0, 1, ... reproduce the sequential order.
        order = np.argsort(ids, kind="stable")
        sorted_ids = ids[order]
        rank = np.empty(m, dtype=np.intp)
        rank[order] = np.arange(m) - np.searchsorted(sorted_ids, sorted_ids)
        accepted = np.empty(m, dtype=bool)
        for r in range(rank.max() + 1):
            sel = np.flatnonzero(rank == r)
            accepted[sel] = self._update_distinct(ids[sel], s[sel], z[sel])
        return accepted

    def _update_distinct(self, ids: np.ndarray, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        dt = s - self.stamp.take(ids)  # +inf for uninitialised tracks
        ok = (dt >= 0.0) & (dt < np.inf)
        if np.count_nonzero(ok) == ids.shape[0]:
            self._kalman(ids, s, dt, z)
            return ok
        fresh = dt == np.inf
        late = dt < 0.0
        self.out_of_sequence[ids[late]] += 1
        self._set(ids[fresh], s[fresh], z[fresh])
        keep = ~(fresh | late)
        if keep.any():
            self._kalman(ids[keep], s[keep], dt[keep], z[keep])
        return ~late

    def _kalman(self, ids: np.ndarray, s: np.ndarray, dt: np.ndarray, z: np.ndarray) -> None:
        """Predict by dt and update, for distinct initialised tracks, written out on the 2x2
        block P2 = [[pp, pv], [pv, vv]] with R2 = diag(rp, rv)."""
        m = ids.shape[0]
        row = self._s.take(ids, axis=0)  # (M, 10) copy, updated in place and written back
        pp, pv, vv = row[:, _PP], row[:, _PV], row[:, _VV]
        d2 = dt * dt
        # Predict: P2 = F P2 F' + Q2, F = [[1, dt], [0, 1]].
        pp = pp + dt * (2.0 * pv + dt * vv) + self._q_pp * (d2 * d2)
        pv = pv + dt * vv + self._q_pv * (d2 * dt)
        vv = vv + self._q_vv * d2
        # Update: S = P2 + R2, K = P2 S^-1, P2 <- (I - K) P2 = R2 S^-1 P2 (filterpy's Joseph form
        # equals this for the optimal gain; this form is symmetric and positive by construction).
        pv2 = pv * pv
        a = pp + self._rp
        c = vv + self._rv
        inv_det = 1.0 / (a * c - pv2)
        k = np.empty((m, 2, 2))  # [[k_pp, k_pv], [k_vp, k_vv]]
        k[:, 0, 0] = (pp * c - pv2) * inv_det
        k[:, 0, 1] = pv * (self._rp * inv_det)
        k[:, 1, 0] = pv * (self._rv * inv_det)
        k[:, 1, 1] = (vv * a - pv2) * inv_det
        x = row[:, _X].reshape(m, 2, 3)  # a view: rows position, velocity
        x[:, 0] += dt[:, None] * x[:, 1]
        x += k @ (z.reshape(m, 2, 3) - x)  # K2 ⊗ I3: the same gain on all three axes
        # Posterior R2 S^-1 P2 = (rp k_pp, rv k_pv, rv k_vv) for (pp, pv, vv), as rp k_vp = rv k_pv.
        row[:, _PP:_T] = k.reshape(m, 4)[:, [0, 1, 3]] * self._post
        row[:, _T] = s
        self._s[ids] = row

    def set_state(self, track_ids: ArrayLike, stamps: ArrayLike, pos: ArrayLike, vel: ArrayLike) -> None:
        """Overwrite tracks with exact states (x = z, P = P0, time = stamp), no filtering and no
        sequence check; the ideal link uses it. With repeated ids the last measurement wins."""
        self._set(*self._inputs(track_ids, stamps, pos, vel))

    def _set(self, ids: np.ndarray, s: np.ndarray, z: np.ndarray) -> None:
        if ids.shape[0] > 1 and np.bincount(ids).max() > 1:
            last = ids.shape[0] - 1 - np.unique(ids[::-1], return_index=True)[1]
            ids, s, z = ids[last], s[last], z[last]
        row = np.empty((ids.shape[0], _NSTATE))
        row[:, _X] = z
        row[:, _PP:_T] = self._c0
        row[:, _T] = s
        self._s[ids] = row

    def predict_to(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Extrapolate every track to ``t`` without changing the filters.

        Returns pos (T, 3), vel (T, 3) and valid (T,): False for tracks never initialised (their
        pos/vel are 0) or whose last accepted measurement is more than ``max_age`` before ``t``
        (their pos/vel are still the extrapolation, which may be far off).
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"TrackBank.predict_to t={t!r} is not finite")
        x, _, valid = self._predict(t)
        return x[:, :3], x[:, 3:], valid

    def _predict(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(T, 6) states at t, age (T,) and valid (T,)."""
        age = t - self.stamp
        x = self.x.copy()
        # Uninitialised tracks have age inf and x = 0; capping the age keeps their position 0, not NaN.
        x[:, :3] += np.minimum(age, 1e300)[:, None] * x[:, 3:]
        return x, age, age <= self.cfg.max_age


# --------------------------------------------------------------------------------------------
# What the simulator and the replay call
# --------------------------------------------------------------------------------------------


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
    """Per-pursuer estimates of teammates and evader through a :class:`RadioLink` (SPEC §5).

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
        self.link = RadioLink(num_pursuers, link_cfg, rng)
        self.num_pursuers = n = self.link.num_nodes
        self.bank = TrackBank(n * (n + 1), tracker_cfg)
        self._ideal = not link_cfg.enabled
        self._nodes = np.arange(n)
        self._evader_tracks = self._nodes * (n + 1) + n
        self._self_tracks = self._nodes * (n + 2)  # track (i, i): unused, overwritten with the own state
        self._payload = np.zeros((2 * n, _NCOL))  # link rows: own states, then evader observations
        self._payload[:n, _SEND] = self._payload[:n, _SUBJ] = self._nodes
        self._payload[n:, _SUBJ] = n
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
            raise ValueError(f"SharedStateEstimator.step t={t!r} must exceed the previous t={self._t!r}")
        n = self.num_pursuers
        own = self._own_states(own_states)
        observed = np.asarray(evader_observed, dtype=bool)
        if observed.shape != (n,):
            if observed.ndim:
                raise ValueError(f"evader_observed has shape {observed.shape}; expected () or ({n},)")
            observed = np.full(n, bool(observed))
        k = np.count_nonzero(observed)
        # One payload row per message: own states, then the observers' evader observations, which
        # double as the observers' own (undelayed) measurement rows with receiver = observer.
        payload = self._payload[: n + k].copy()
        payload[:, _STAMP] = t
        payload[:n, 2:8] = own
        if k:
            if evader_state is None:
                raise ValueError("evader_observed is set but evader_state is None")
            ev = np.asarray(evader_state, dtype=np.float64)
            if ev.shape == (n, 6):
                ev = ev[observed]
            elif ev.shape != (6,):
                raise ValueError(f"evader_state has shape {ev.shape}; expected (6,) or ({n}, 6)")
            payload[n:, 2:8] = ev
            if np.count_nonzero(np.isfinite(payload[n:, 2:8])) != 6 * k:
                raise ValueError("evader_state is not finite")
            payload[n:, _SEND] = payload[n:, _RECV] = self._nodes[observed]
        self._t = t
        self.link._transmit(t, payload, payload[:, _SEND].astype(np.intp))

        rows = self.link._deliver(t)
        if k:  # observers drop evader relays, then add their own observation (see class doc)
            relay_to_observer = (rows[:, _SUBJ] == n) & observed[rows[:, _RECV].astype(np.intp)]
            rows = np.concatenate([rows[~relay_to_observer], payload[n:]])
        if rows.shape[0]:
            ids = (rows[:, _RECV] * (n + 1) + rows[:, _SUBJ]).astype(np.intp)
            self._fuse(ids, rows[:, _STAMP], rows[:, 2:8])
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
            raise ValueError(f"SharedStateEstimator.fuse t={t!r} must exceed the previous t={self._t!r}")
        n = self.num_pursuers
        own = self._own_states(own_states)
        recv = np.asarray(receivers, dtype=np.intp).reshape(-1)
        subj = np.asarray(subjects, dtype=np.intp).reshape(-1)
        if recv.shape != subj.shape:
            raise ValueError(f"receivers {recv.shape} and subjects {subj.shape} differ in length")
        if recv.size and (recv.min() < 0 or recv.max() >= n or subj.min() < 0 or subj.max() > n):
            raise ValueError(f"fuse: receivers must lie in [0, {n - 1}] and subjects in [0, {n}]")
        ids, s, z = self.bank._inputs(recv * (n + 1) + subj, stamps, pos, vel)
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
        (self.bank._set if self._ideal else self.bank._update)(ids, stamps, states)

    def _estimate(self, t: float, own: np.ndarray) -> SharedEstimate:
        """Every track extrapolated to ``t``, own states on the diagonal, as a SharedEstimate."""
        n = self.num_pursuers
        x, age, valid = self.bank._predict(t)
        x *= valid[:, None]  # invalid entries read 0 (x is finite: inputs are checked)
        self_rows = self._self_tracks
        x[self_rows] = own
        valid[self_rows] = True
        age[self_rows] = 0.0
        est, valid, age = x.reshape(n, n + 1, 6), valid.reshape(n, n + 1), age.reshape(n, n + 1)
        return SharedEstimate(est[:, :n], valid[:, :n], age[:, :n], est[:, n], valid[:, n], age[:, n])
