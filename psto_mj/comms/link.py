"""The radio link: lossy, delayed, rate-limited broadcast of state messages between nodes.

Every node broadcasts state messages ``(stamp, pos, vel)`` about a *subject* (itself, or the
evader it observes) to all other nodes. Each (message, receiver) pair is lost or delayed
independently; a node transmits at most once per ``1 / send_rate_hz``. All randomness comes from
one ``numpy.random.Generator``, drawn in a fixed order, so a seed fixes every delivery.

Messages in flight are rows of one float64 table (layout: the ``COL_*`` constants below).
:meth:`RadioLink.send` / :meth:`RadioLink.deliver` take and return ordinary arrays;
:meth:`RadioLink.transmit_rows` / :meth:`RadioLink.deliver_rows` exchange the rows themselves,
for a caller that builds them once per step and wants no per-call conversion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from psto_mj.validation import check_bool, check_int, check_positive, check_real

__all__ = [
    "COL_ARRIVAL",
    "COL_POS",
    "COL_RECEIVER",
    "COL_SENDER",
    "COL_STAMP",
    "COL_STATE",
    "COL_SUBJECT",
    "COL_VEL",
    "ROW_WIDTH",
    "LinkConfig",
    "Messages",
    "RadioLink",
]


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
        o = "LinkConfig"
        check_real(o, "latency_mean", self.latency_mean, 0.0, 10.0)
        check_real(o, "latency_jitter", self.latency_jitter, 0.0, 10.0)
        check_real(o, "loss", self.loss, 0.0, 1.0)
        # inf is a valid rate (transmit on every call); check_positive alone would reject it.
        if not (isinstance(self.send_rate_hz, float) and self.send_rate_hz == math.inf):
            check_positive(o, ("send_rate_hz", self.send_rate_hz))
        check_real(o, "position_noise", self.position_noise, 0.0, 100.0)
        check_real(o, "velocity_noise", self.velocity_noise, 0.0, 100.0)
        # numpy's bool (e.g. a flag read back from an array) has always been accepted.
        if not isinstance(self.enabled, np.bool_):
            check_bool(o, "enabled", self.enabled)


# Row layout of the table of messages in flight, and of transmit_rows / deliver_rows: one float64
# row per (message, receiver). The integer columns are exact in float64, and one flat table keeps
# a send or a delivery to one concatenate and one split.
COL_ARRIVAL = 0  # s, when the row reaches its receiver (set by the link)
COL_STAMP = 1  # s, time the state refers to (set by the sender)
COL_POS = slice(2, 5)
COL_VEL = slice(5, 8)
COL_STATE = slice(2, 8)  # pos, then vel
COL_RECEIVER = 8  # set by the link
COL_SENDER = 9
COL_SUBJECT = 10
ROW_WIDTH = 11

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
    """The Messages view of delivered rows (receiver, sender and subject are the last columns)."""
    ints = rows[:, COL_RECEIVER:].astype(np.intp)
    return Messages(
        receiver=ints[:, 0],
        sender=ints[:, 1],
        subject=ints[:, 2],
        stamp=rows[:, COL_STAMP],
        arrival=rows[:, COL_ARRIVAL],
        pos=rows[:, COL_POS],
        vel=rows[:, COL_VEL],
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
        check_int("RadioLink", "num_nodes", num_nodes, 1)
        if not isinstance(cfg, LinkConfig):
            raise TypeError(f"RadioLink.cfg must be a LinkConfig, got {type(cfg).__name__}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"RadioLink.rng must be a numpy.random.Generator, got {type(rng).__name__}")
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
        self._pending = np.empty((0, ROW_WIDTH))
        self._now = -np.inf

    @property
    def num_pending(self) -> int:
        """(message, receiver) pairs sent but not yet delivered."""
        return self._pending.shape[0]

    @property
    def next_arrival(self) -> float:
        """Earliest arrival time among the pairs in flight (inf when none is)."""
        return float(self._pending[:, COL_ARRIVAL].min()) if self._pending.shape[0] else math.inf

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
            raise ValueError(
                f"RadioLink.send senders must lie in [0, {self.num_nodes - 1}], got {senders.tolist()}"
            )
        if k and subjects.min() < 0:
            raise ValueError(f"RadioLink.send subjects must be >= 0, got {subjects.tolist()}")
        if not (np.isfinite(states).all() and np.isfinite(stamps).all()):
            raise ValueError("RadioLink.send pos, vel and stamps must be finite, got non-finite values")
        payload = np.empty((k, ROW_WIDTH))
        payload[:, COL_STAMP] = stamps
        payload[:, COL_STATE] = states
        payload[:, COL_SENDER] = senders
        payload[:, COL_SUBJECT] = subjects
        return self._transmit(t, payload, senders)

    def transmit_rows(self, t: float, rows: np.ndarray) -> np.ndarray:
        """:meth:`send` for messages already laid out as rows, without send's input checks.

        ``rows`` (K, ROW_WIDTH) float64 has the stamp, state, sender and subject columns filled
        (finite states, senders in ``[0, num_nodes)``: the caller vouches for them) and is not
        modified. Throttling, loss, latency, noise and the time check are those of :meth:`send`;
        returns the (K,) transmitted mask.
        """
        return self._transmit(float(t), rows, rows[:, COL_SENDER].astype(np.intp))

    def _transmit(self, t: float, payload: np.ndarray, senders: np.ndarray) -> np.ndarray:
        """Send the rows of ``payload`` (not modified) from ``senders`` (K,); returns the transmitted mask."""
        if not t >= self._now:  # also rejects NaN
            raise ValueError(
                f"RadioLink.send t must not be earlier than the previous send at t={self._now!r}, got {t!r}"
            )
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
                payload[:, COL_STATE] += self.rng.standard_normal((payload.shape[0], 6)) * self._noise
        else:
            sent = np.ones(k, dtype=bool)
        rows = payload.repeat(self.num_nodes - 1, axis=0)
        rows[:, COL_RECEIVER] = self._receivers.take(senders, axis=0).ravel()
        if cfg.enabled:
            m = rows.shape[0]
            # Draw loss and latency for every pair, lost or not, so the stream stays aligned.
            kept = self.rng.random(m) >= cfg.loss if cfg.loss > 0.0 else slice(None)
            latency = self.rng.standard_normal(m)
            latency *= cfg.latency_jitter
            latency += cfg.latency_mean
            np.maximum(latency, 0.0, out=latency)
            rows[:, COL_ARRIVAL] = latency + t
            rows = rows[kept]
        else:
            rows[:, COL_ARRIVAL] = t
        if rows.shape[0]:
            self._pending = np.concatenate([self._pending, rows]) if self._pending.shape[0] else rows
        return sent

    def deliver(self, t: float) -> Messages:
        """Remove and return every message that arrived at or before ``t``, sorted by arrival time
        (ties keep send order). Stamps are the senders' original ones."""
        return _messages(self.deliver_rows(t))

    def deliver_rows(self, t: float) -> np.ndarray:
        """:meth:`deliver` as rows: (M, ROW_WIDTH), in arrival order, the caller's to modify."""
        t = float(t)
        pend = self._pending
        if not pend.shape[0]:
            return pend
        due = pend[:, COL_ARRIVAL] <= t
        if not np.count_nonzero(due):
            return pend[:0]
        out = pend[due]
        self._pending = pend[~due]
        if out.shape[0] > 1:
            out = out[np.argsort(out[:, COL_ARRIVAL], kind="stable")]
        return out
