"""A batch of constant-velocity Kalman filters, one per (receiver, subject) track.

:class:`TrackBank` holds every track as a row of one table and fuses a batch of measurements in
one compiled pass; ``filterpy.kalman.KalmanFilter`` driven with the same F, Q, H, R is the
reference (``tests/comms/test_comms.py`` checks x and P against it to 1e-9).

State convention (filterpy's ``order_by_dim=False``): ``x = [px, py, pz, vx, vy, vz]``,
``F = [[I, dt I], [0, I]]``, ``z = H x`` with ``H = I6`` (position and velocity are measured).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from filterpy.common import Q_discrete_white_noise
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import ArrayLike

from psto_mj.validation import check_int, check_positive, check_real

__all__ = ["TrackBank", "TrackerConfig"]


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
        o = "TrackerConfig"
        check_real(o, "accel_std", self.accel_std, 0.0, 1e3)
        # Strictly positive: R and P0 must keep the innovation covariance invertible.
        for name in ("position_std", "velocity_std", "initial_position_std", "initial_velocity_std"):
            check_real(o, name, getattr(self, name), 0.0, 1e3, lo_open=True)
        # inf is a valid age (tracks never go stale); check_positive alone would reject it.
        if not (isinstance(self.max_age, float) and self.max_age == math.inf):
            check_positive(o, ("max_age", self.max_age))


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
    (T, 10) table, one row per track, which one compiled pass updates in place.

    The equations are filterpy's (predict ``x = F x``, ``P = F P F' + Q``; update with ``H = I6``,
    ``K = P S^-1``) evaluated in batch. F, Q, R and P0 act identically on x, y and z and never
    couple them, so every covariance is ``P2 ⊗ I3`` for one 2x2 (position, velocity) block per
    track: that block is what is stored (``P`` assembles the 6x6 view) and a measurement costs a
    few dozen scalar operations (2 µs for a batch of 15, against 37 µs for the same formulas as
    numpy array operations, whose results it reproduces bit for bit).

    Checked entry points take ordinary arrays (:meth:`update`, :meth:`set_state`,
    :meth:`predict_to`); the ``*_unchecked`` forms and :meth:`extrapolate` skip the input checks
    for a caller that builds valid arrays itself once per step.
    """

    def __init__(self, num_tracks: int, cfg: TrackerConfig) -> None:
        check_int("TrackBank", "num_tracks", num_tracks, 1)
        if not isinstance(cfg, TrackerConfig):
            raise TypeError(f"TrackBank.cfg must be a TrackerConfig, got {type(cfg).__name__}")
        self.num_tracks = int(num_tracks)
        self.cfg = cfg
        q = cfg.accel_std**2
        self._q_pp, self._q_pv, self._q_vv = q * _Q1[0, 0], q * _Q1[0, 1], q * _Q1[1, 1]
        self._rp, self._rv = cfg.position_std**2, cfg.velocity_std**2  # per-axis R = diag(rp, rv)
        self._c0 = np.array([cfg.initial_position_std**2, 0.0, cfg.initial_velocity_std**2])
        # What the compiled fusion takes (see _fuse_in_order), built once.
        self._prm = np.array([self._q_pp, self._q_pv, self._q_vv, self._rp, self._rv, *self._c0])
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

    def check_measurements(
        self, track_ids: ArrayLike, stamps: ArrayLike, pos: ArrayLike, vel: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The arguments of :meth:`update` checked and converted to what the ``*_unchecked``
        methods take: ids (M,) intp, stamps (M,) and states (M, 6) float64 (pos, then vel)."""
        ids = np.asarray(track_ids, dtype=np.intp).reshape(-1)
        m = ids.shape[0]
        s = np.asarray(stamps, dtype=np.float64).reshape(-1)
        if s.shape[0] != m:
            s = np.full(m, s[0]) if s.shape[0] == 1 else s.reshape(m)  # a scalar stamp, or a clear error
        z = np.concatenate([np.reshape(pos, (m, 3)), np.reshape(vel, (m, 3))], axis=1).astype(np.float64)
        if m and (ids.min() < 0 or ids.max() >= self.num_tracks):
            hi = self.num_tracks - 1
            raise ValueError(f"TrackBank track_ids must lie in [0, {hi}], got {ids.tolist()}")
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
        return self.update_unchecked(*self.check_measurements(track_ids, stamps, pos, vel))

    def update_unchecked(self, ids: np.ndarray, stamps: np.ndarray, states: np.ndarray) -> np.ndarray:
        """:meth:`update` for arrays that need no checks: ``ids`` (M,) intp in ``[0, num_tracks)``,
        ``stamps`` (M,) and ``states`` (M, 6) finite float64 (pos, then vel)."""
        accepted = np.empty(ids.shape[0], dtype=np.bool_)
        if ids.shape[0]:
            _fuse_in_order(
                self._s,
                self.out_of_sequence,
                ids,
                stamps,
                states,
                self._prm,
                accepted,
            )
        return accepted

    def set_state(self, track_ids: ArrayLike, stamps: ArrayLike, pos: ArrayLike, vel: ArrayLike) -> None:
        """Overwrite tracks with exact states (x = z, P = P0, time = stamp), no filtering and no
        sequence check; the ideal link uses it. With repeated ids the last measurement wins."""
        self.set_unchecked(*self.check_measurements(track_ids, stamps, pos, vel))

    def set_unchecked(self, ids: np.ndarray, stamps: np.ndarray, states: np.ndarray) -> None:
        """:meth:`set_state` for arrays that need no checks (as for :meth:`update_unchecked`)."""
        s, z = stamps, states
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
            raise ValueError(f"TrackBank.predict_to t must be finite, got {t!r}")
        x, _, valid = self.extrapolate(t)
        return x[:, :3], x[:, 3:], valid

    def extrapolate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`predict_to` without its check of ``t``, as full states and with ages.

        Returns x (T, 6) (a fresh array, the caller's to modify), age (T,) = ``t`` minus the
        track's time (inf if never initialised) and valid (T,) as in :meth:`predict_to`.
        """
        age = t - self.stamp
        x = self.x.copy()
        # Uninitialised tracks have age inf and x = 0; capping the age keeps their position 0, not NaN.
        x[:, :3] += np.minimum(age, 1e300)[:, None] * x[:, 3:]
        return x, age, age <= self.cfg.max_age


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (LLVM's fma)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@numba.njit(cache=True, error_model="numpy")  # x / 0 gives inf or nan, as numpy's did
def _fuse_in_order(table, out_of_sequence, ids, stamps, z, prm, accepted) -> None:
    """Fuse measurements one after another (what :meth:`TrackBank.update` promises): a track's
    first one sets x = z, P = P0; one older than its track is counted and dropped; the rest
    predict the track by dt and update it, written out on the 2x2 block P2 = [[pp, pv], [pv, vv]]
    with R2 = diag(rp, rv). ``prm`` = (q_pp, q_pv, q_vv, rp, rv, P0's pp, pv, vv).

    The expressions are those of the batched numpy form this replaces, in its order of operations,
    so the filters are bit for bit what they were: ``K2 @ (z - x)`` as numpy's matmul computes it
    (OpenBLAS's kernel: the second product fused onto the first, ``fma(k1, d1, k0 * d0)``)."""
    q_pp, q_pv, q_vv, rp, rv = prm[0], prm[1], prm[2], prm[3], prm[4]
    for m in range(ids.shape[0]):
        row = table[ids[m]]
        s = stamps[m]
        dt = s - row[_T]  # +inf for an uninitialised track
        if dt < 0.0:
            out_of_sequence[ids[m]] += 1
            accepted[m] = False
            continue
        accepted[m] = True
        if dt == np.inf:
            for j in range(6):
                row[j] = z[m, j]
            row[_PP], row[_PV], row[_VV] = prm[5], prm[6], prm[7]
            row[_T] = s
            continue
        pp, pv, vv = row[_PP], row[_PV], row[_VV]
        d2 = dt * dt
        # Predict: P2 = F P2 F' + Q2, F = [[1, dt], [0, 1]].
        pp = pp + dt * (2.0 * pv + dt * vv) + q_pp * (d2 * d2)
        pv = pv + dt * vv + q_pv * (d2 * dt)
        vv = vv + q_vv * d2
        # Update: S = P2 + R2, K = P2 S^-1, P2 <- (I - K) P2 = R2 S^-1 P2 (filterpy's Joseph form
        # equals this for the optimal gain; this form is symmetric and positive by construction).
        pv2 = pv * pv
        a = pp + rp
        c = vv + rv
        inv_det = 1.0 / (a * c - pv2)
        k00 = (pp * c - pv2) * inv_det
        k01 = pv * (rp * inv_det)
        k10 = pv * (rv * inv_det)
        k11 = (vv * a - pv2) * inv_det
        for j in range(3):  # K2 ⊗ I3: the same gain on all three axes
            p = row[j] + dt * row[3 + j]
            v = row[3 + j]
            d0 = z[m, j] - p
            d1 = z[m, 3 + j] - v
            row[j] = p + _fma(k01, d1, k00 * d0)
            row[3 + j] = v + _fma(k11, d1, k10 * d0)
        # Posterior R2 S^-1 P2 = (rp k_pp, rv k_pv, rv k_vv) for (pp, pv, vv), as rp k_vp = rv k_pv.
        row[_PP], row[_PV], row[_VV] = k00 * rp, k01 * rv, k11 * rv
        row[_T] = s
