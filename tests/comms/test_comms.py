"""Radio link statistics, batch Kalman filter vs filterpy, and the shared-state estimator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from psto_mj.comms import LinkConfig, RadioLink, SharedStateEstimator, TrackBank, TrackerConfig
from psto_mj.validation import ConfigError

DT = 0.1  # control step of the simulator


def _phi(x: float) -> float:
    return math.exp(-0.5 * x * x) / math.sqrt(2.0 * math.pi)


def _cdf(x: float) -> float:
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def _rectified_normal_moments(mu: float, sigma: float) -> tuple[float, float]:
    """Mean and std of max(0, N(mu, sigma^2)), the documented latency distribution."""
    a = mu / sigma
    mean = mu * _cdf(a) + sigma * _phi(a)
    second = (mu * mu + sigma * sigma) * _cdf(a) + mu * sigma * _phi(a)
    return mean, math.sqrt(second - mean * mean)


def _drive(link: RadioLink, steps: int, senders=(0,), t0: float = 0.0):
    """Each sender broadcasts its own state every control step; returns every delivery in order."""
    out = []
    senders = np.asarray(senders)
    for i in range(steps):
        t = t0 + i * DT
        link.send(t, senders, senders, np.full((len(senders), 3), float(i)), np.zeros((len(senders), 3)))
        out.append(link.deliver(t))
    out.append(link.deliver(math.inf))
    return out


def _concat(deliveries, field):
    return np.concatenate([getattr(m, field) for m in deliveries])


# --------------------------------------------------------------------------------------------
# Link statistics
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mean", "jitter", "loss"),
    [(0.05, 0.02, 0.05), (0.2, 0.05, 0.2), (0.01, 0.02, 0.0)],  # the last one is 31 % rectified
)
def test_latency_jitter_and_loss_match_config(mean, jitter, loss):
    n = 20_000
    link = RadioLink(
        2, LinkConfig(latency_mean=mean, latency_jitter=jitter, loss=loss), np.random.default_rng(1)
    )
    deliveries = _drive(link, n)
    latency = _concat(deliveries, "arrival") - _concat(deliveries, "stamp")
    received = latency.size
    # Tolerances are 4 standard errors of the estimate: a correct link fails < 1e-4 of the time.
    p_hat = 1.0 - received / n
    assert abs(p_hat - loss) <= 4.0 * math.sqrt(max(loss * (1 - loss), 1e-12) / n)
    exp_mean, exp_std = _rectified_normal_moments(mean, jitter)
    assert abs(latency.mean() - exp_mean) <= 4.0 * exp_std / math.sqrt(received)
    assert (
        abs(latency.std() - exp_std) <= 4.0 * exp_std / math.sqrt(2.0 * received) * 1.5
    )  # 1.5: not Gaussian
    zero = np.mean(latency == 0.0)
    p0 = _cdf(-mean / jitter)
    assert abs(zero - p0) <= 4.0 * math.sqrt(p0 * (1 - p0) / received) + 1e-4
    assert latency.min() >= 0.0
    assert link.num_pending == 0


def test_deliver_returns_only_arrived_messages_in_arrival_order():
    link = RadioLink(3, LinkConfig(latency_mean=0.15, latency_jitter=0.1, loss=0.1), np.random.default_rng(2))
    reordered = 0
    for i in range(2000):
        t = i * DT
        link.send(t, [0, 1], [0, 1], np.zeros((2, 3)), np.zeros((2, 3)))
        m = link.deliver(t)
        assert np.all(m.arrival <= t)
        assert np.all(np.diff(m.arrival) >= 0.0)
        assert np.all(m.receiver != m.sender)
        for r in range(3):  # a stamp older than one already delivered to the same receiver = reordering
            reordered += int(np.any(np.diff(m.stamp[(m.receiver == r) & (m.sender == 0)]) < 0))
        assert link.next_arrival > t  # what stays queued has not arrived yet
    assert reordered > 0  # jitter 0.1 s > send period: messages do overtake each other


def test_loss_is_independent_per_receiver():
    n, loss = 20_000, 0.3
    link = RadioLink(3, LinkConfig(loss=loss), np.random.default_rng(3))
    deliveries = _drive(link, n)
    recv, stamp = _concat(deliveries, "receiver"), _concat(deliveries, "stamp")
    got = np.zeros((n, 3), dtype=bool)
    got[np.rint(stamp / DT).astype(int), recv] = True
    assert not got[:, 0].any()  # a sender does not hear itself
    both_lost = np.mean(~got[:, 1] & ~got[:, 2])
    assert abs(both_lost - loss**2) <= 4.0 * math.sqrt(loss**2 * (1 - loss**2) / n)


# --------------------------------------------------------------------------------------------
# Send rate, determinism, ideal link
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("rate", "every"), [(10.0, 1), (5.0, 2), (7.0, 2), (3.0, 4), (math.inf, 1)])
def test_send_rate_throttles_from_last_transmission(rate, every):
    link = RadioLink(2, LinkConfig(send_rate_hz=rate, loss=0.0), np.random.default_rng(0))
    sent = [bool(link.send(i * DT, 0, 0, np.zeros(3), np.zeros(3))[0]) for i in range(200)]
    assert sent == [i % every == 0 for i in range(200)]


def test_messages_of_one_instant_form_one_transmission():
    link = RadioLink(3, LinkConfig(send_rate_hz=5.0, loss=0.0), np.random.default_rng(0))
    assert link.send(0.0, 0, 0, np.zeros(3), np.zeros(3)).all()
    assert link.send(0.0, 0, 3, np.ones(3), np.zeros(3)).all()  # same node, same instant: allowed
    assert not link.send(0.1, [0, 0], [0, 3], np.zeros((2, 3)), np.zeros((2, 3))).any()
    assert link.send(0.1, 1, 1, np.zeros(3), np.zeros(3)).all()  # throttle is per node
    assert link.send(0.2, [0, 0], [0, 3], np.zeros((2, 3)), np.zeros((2, 3))).all()


def test_same_seed_same_deliveries_other_seed_differs():
    cfg = LinkConfig(latency_jitter=0.05, loss=0.2, position_noise=0.1, velocity_noise=0.1)

    def run(seed):
        deliveries = _drive(RadioLink(4, cfg, np.random.default_rng(seed)), 500, senders=(0, 1, 2, 3))
        return np.concatenate(
            [
                np.column_stack([m.receiver, m.sender, m.subject, m.stamp, m.arrival, m.pos, m.vel])
                for m in deliveries
            ]
        )

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)
    link = RadioLink(4, cfg, np.random.default_rng(7))
    _drive(link, 10)
    link.reset()
    assert link.num_pending == 0


def test_disabled_link_is_instant_lossless_exact_and_unthrottled():
    cfg = LinkConfig(enabled=False, loss=0.9, latency_mean=1.0, send_rate_hz=1.0, position_noise=1.0)
    link = RadioLink(3, cfg, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for i in range(50):
        t = i * DT
        pos, vel = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        assert link.send(t, [0, 1, 2], [0, 1, 2], pos, vel).all()
        m = link.deliver(t)
        assert len(m) == 6
        np.testing.assert_array_equal(m.arrival, t)
        np.testing.assert_array_equal(m.pos, pos[m.sender])
        np.testing.assert_array_equal(m.vel, vel[m.sender])


def test_disabled_link_estimator_returns_true_states():
    n = 4
    est = SharedStateEstimator(n, LinkConfig(enabled=False), TrackerConfig(), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    last_evader = None
    for i in range(1, 60):
        t = i * DT
        own = rng.normal(size=(n, 6))
        evader = rng.normal(size=6)
        observed = rng.random(n) < 0.3 if i < 40 else np.zeros(n, bool)
        out = est.step(t, own, evader, observed)
        np.testing.assert_array_equal(out.teammates, np.broadcast_to(own, (n, n, 6)))
        assert out.teammates_valid.all()
        np.testing.assert_array_equal(out.teammates_age, 0.0)
        if observed.any():
            np.testing.assert_array_equal(out.evader, np.broadcast_to(evader, (n, 6)))
            np.testing.assert_array_equal(out.evader_age, 0.0)
            last_evader, last_t = evader, t
        elif last_evader is not None:  # held at constant velocity until max_age, then invalid
            age = t - last_t
            assert out.evader_valid.all() == (age <= 1.0)
            if age <= 1.0:
                expect = np.concatenate([last_evader[:3] + age * last_evader[3:], last_evader[3:]])
                np.testing.assert_allclose(out.evader, np.broadcast_to(expect, (n, 6)), rtol=0, atol=1e-12)
            else:
                np.testing.assert_array_equal(out.evader, 0.0)


# --------------------------------------------------------------------------------------------
# Batch Kalman filter
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.0, 0.05, 0.1, 0.37, 2.0])
def test_q_block_is_filterpys(dt):
    cfg = TrackerConfig(accel_std=1.7)
    bank = TrackBank(1, cfg)
    bank.update([0], 0.0, np.zeros((1, 3)), np.zeros((1, 3)))
    p0 = bank.P[0]
    bank.update([0], dt, np.zeros((1, 3)), np.zeros((1, 3)))
    # Rebuild the prediction with filterpy's matrices and check the posterior.
    kf = _reference_kf(cfg, bank)
    kf.x, kf.P = np.zeros(6), p0
    _ref_step(kf, cfg, dt, np.zeros(6))
    np.testing.assert_allclose(bank.P[0], kf.P, rtol=0, atol=1e-12)
    q = Q_discrete_white_noise(dim=2, dt=dt, var=cfg.accel_std**2, block_size=3, order_by_dim=False)
    assert np.count_nonzero(q) == (12 if dt else 0)  # block structure the bank relies on


def _reference_kf(cfg: TrackerConfig, bank: TrackBank) -> KalmanFilter:
    kf = KalmanFilter(dim_x=6, dim_z=6)
    kf.H = np.eye(6)
    kf.R = bank.R
    np.testing.assert_array_equal(np.diag(kf.R), [cfg.position_std**2] * 3 + [cfg.velocity_std**2] * 3)
    return kf


def _ref_step(kf: KalmanFilter, cfg: TrackerConfig, dt: float, z: np.ndarray) -> None:
    kf.F = np.eye(6)
    kf.F[:3, 3:] = dt * np.eye(3)
    kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=cfg.accel_std**2, block_size=3, order_by_dim=False)
    kf.predict()
    kf.update(z)


def test_batch_filter_matches_filterpy_reference():
    cfg = TrackerConfig(accel_std=1.3, position_std=0.07, velocity_std=0.2, initial_velocity_std=0.8)
    num = 5
    bank = TrackBank(num, cfg)
    kfs = [_reference_kf(cfg, bank) for _ in range(num)]
    stamp = [-math.inf] * num
    rng = np.random.default_rng(0)
    rejected = np.zeros(num, dtype=int)
    for step in range(400):
        m = int(rng.integers(0, 8))  # batches with repeated tracks and late messages
        ids = rng.integers(0, num, size=m)
        stamps = step * DT + rng.uniform(-0.3, 0.1, size=m)
        z = rng.normal(size=(m, 6)) * [3, 3, 3, 1, 1, 1]
        accepted = bank.update(ids, stamps, z[:, :3], z[:, 3:])
        for j, (i, s) in enumerate(
            zip(ids, stamps, strict=True)
        ):  # the same sequence, one measurement at a time
            if stamp[i] == -math.inf:
                kfs[i].x, kfs[i].P = z[j].copy(), bank.P0
            elif s < stamp[i]:
                rejected[i] += 1
                assert not accepted[j]
                continue
            else:
                _ref_step(kfs[i], cfg, s - stamp[i], z[j])
            assert accepted[j]
            stamp[i] = s
        for i in range(num):
            if stamp[i] > -math.inf:
                np.testing.assert_allclose(bank.x[i], kfs[i].x, rtol=0, atol=1e-9)
                np.testing.assert_allclose(bank.P[i], kfs[i].P, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(bank.out_of_sequence, rejected)
    np.testing.assert_array_equal(bank.stamp, stamp)
    assert rejected.sum() > 100


def _numpy_kalman(bank: TrackBank, table: np.ndarray, ids, s, dt, z) -> None:
    """The batched numpy form of one Kalman step on distinct initialised tracks (the reference
    the compiled fusion must equal bit for bit: the committed evaluation grids were made with it)."""
    m = ids.shape[0]
    row = table[ids]
    pp, pv, vv = row[:, 6], row[:, 7], row[:, 8]
    d2 = dt * dt
    pp = pp + dt * (2.0 * pv + dt * vv) + bank._q_pp * (d2 * d2)
    pv = pv + dt * vv + bank._q_pv * (d2 * dt)
    vv = vv + bank._q_vv * d2
    pv2, a, c = pv * pv, pp + bank._rp, vv + bank._rv
    inv_det = 1.0 / (a * c - pv2)
    k = np.empty((m, 2, 2))
    k[:, 0, 0], k[:, 0, 1] = (pp * c - pv2) * inv_det, pv * (bank._rp * inv_det)
    k[:, 1, 0], k[:, 1, 1] = pv * (bank._rv * inv_det), (vv * a - pv2) * inv_det
    x = row[:, :6].reshape(m, 2, 3)
    x[:, 0] += dt[:, None] * x[:, 1]
    x += k @ (z.reshape(m, 2, 3) - x)
    row[:, 6:9] = k.reshape(m, 4)[:, [0, 1, 3]] * [bank._rp, bank._rv, bank._rv]
    row[:, 9] = s
    table[ids] = row


def _matmul_fuses_like_openblas() -> bool:
    """Whether numpy's 2x2 @ 2x3 matmul here rounds as ``fma(k1, d1, k0 * d0)`` (OpenBLAS's FMA
    kernels, as on the machines the grids were made on)."""
    rng = np.random.default_rng(5)
    k, d = rng.normal(size=(4000, 2, 2)), rng.normal(size=(4000, 2, 3))
    plain = k[:, :, :1] * d[:, None, 0] + k[:, :, 1:] * d[:, None, 1]
    return bool(np.any((k @ d) != plain))


@pytest.mark.skipif(not _matmul_fuses_like_openblas(), reason="numpy's matmul does not use FMA here")
def test_compiled_fusion_is_bitwise_the_batched_numpy_form():
    cfg = TrackerConfig(accel_std=1.7, position_std=0.04)
    num = 12
    bank = TrackBank(num, cfg)
    table = np.zeros((num, 10))
    table[:, 9] = -np.inf
    rng = np.random.default_rng(11)
    for step in range(300):
        m = int(rng.integers(0, 10))  # repeated tracks, late and first measurements
        ids = rng.integers(0, num, size=m).astype(np.intp)
        stamps = step * DT - rng.uniform(0.0, 0.3, size=m)
        z = rng.normal(size=(m, 6)) * 4
        accepted = bank.update_unchecked(ids, stamps, z)
        for j in range(m):  # the reference, one measurement at a time
            i, dt = ids[j : j + 1], stamps[j : j + 1] - table[ids[j], 9]
            assert accepted[j] == (dt[0] >= 0)
            if dt[0] == np.inf:
                table[i[0]] = [*z[j], *bank._c0, stamps[j]]
            elif dt[0] >= 0:
                _numpy_kalman(bank, table, i, stamps[j : j + 1], dt, z[j : j + 1])
    assert np.array_equal(bank._s.view(np.int64), table.view(np.int64))


def test_out_of_sequence_measurement_is_discarded_and_counted():
    bank = TrackBank(2, TrackerConfig())
    bank.update([0], 1.0, [[1.0, 2.0, 3.0]], [[0.5, 0.0, 0.0]])
    bank.update([0], 1.2, [[1.1, 2.0, 3.0]], [[0.5, 0.0, 0.0]])
    x, p = bank.x.copy(), bank.P.copy()
    accepted = bank.update([0, 1], [1.1, 0.5], [[9.0, 9.0, 9.0], [0.0, 0.0, 0.0]], np.zeros((2, 3)))
    np.testing.assert_array_equal(accepted, [False, True])  # track 1 had nothing: initialised
    np.testing.assert_array_equal(bank.x[0], x[0])
    np.testing.assert_array_equal(bank.P[0], p[0])
    assert bank.stamp[0] == 1.2
    np.testing.assert_array_equal(bank.out_of_sequence, [1, 0])
    assert bank.update([0], 1.2, [[1.1, 2.0, 3.0]], [[0.5, 0.0, 0.0]]).all()  # same stamp: fused


def test_estimator_never_moves_a_track_backwards_under_reordering():
    link = LinkConfig(latency_mean=0.15, latency_jitter=0.1, loss=0.0)
    est = SharedStateEstimator(3, link, TrackerConfig(), np.random.default_rng(4))
    prev = est.bank.stamp.copy()
    for i in range(1, 300):
        est.step(i * DT, np.zeros((3, 6)))
        assert np.all(est.bank.stamp >= prev)
        prev = est.bank.stamp.copy()
    assert est.bank.out_of_sequence.sum() > 0


def test_predict_to_extrapolates_without_changing_state_and_flags_stale():
    bank = TrackBank(3, TrackerConfig(max_age=0.5))
    bank.update([0, 1], [1.0, 0.2], [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [[2.0, 0.0, -1.0], [1.0, 1.0, 1.0]])
    before = bank.x.copy(), bank.P.copy(), bank.stamp.copy()
    pos, vel, valid = bank.predict_to(1.25)
    np.testing.assert_allclose(pos[0], [1.5, 0.0, -0.25])
    np.testing.assert_allclose(vel[0], [2.0, 0.0, -1.0])
    np.testing.assert_array_equal(valid, [True, False, False])  # track 1 is 1.05 s old, track 2 never seen
    np.testing.assert_array_equal(pos[2], 0.0)
    for a, b in zip(before, (bank.x, bank.P, bank.stamp), strict=True):
        np.testing.assert_array_equal(a, b)
    assert bank.predict_to(1.5)[2][0]  # exactly max_age: still valid
    assert not bank.predict_to(1.5 + 1e-9)[2][0]
    bank.reset()
    assert not bank.predict_to(0.0)[2].any()


def test_estimator_reports_lost_teammates_and_evader_after_max_age():
    tracker = TrackerConfig(max_age=0.55)
    est = SharedStateEstimator(3, LinkConfig(loss=0.0), tracker, np.random.default_rng(0))
    own = np.zeros((3, 6))
    evader = np.array([5.0, 0.0, 1.0, 1.0, 0.0, 0.0])
    for i in range(1, 11):
        out = est.step(i * DT, own, evader, np.array([True, False, False]))
    assert out.teammates_valid.all() and out.evader_valid.all()
    np.testing.assert_array_equal(out.evader_age[0], 0.0)  # the observer has it onboard
    for i in range(11, 30):
        out = est.step(i * DT, own)  # evader out of sight: extrapolated, then lost
        age = out.evader_age
        np.testing.assert_array_equal(out.evader_valid, age <= 0.55)
        np.testing.assert_array_equal(out.evader[~out.evader_valid], 0.0)
    assert not out.evader_valid.any()
    assert out.teammates_valid.all()  # teammates keep talking

    down = SharedStateEstimator(3, LinkConfig(loss=1.0), tracker, np.random.default_rng(0))
    for i in range(1, 5):
        out = down.step(i * DT, own, evader, np.array([True, False, False]))
    np.testing.assert_array_equal(out.teammates_valid, np.eye(3, dtype=bool))  # only oneself
    np.testing.assert_array_equal(out.evader_valid, [True, False, False])  # only the observer
    np.testing.assert_array_equal(out.teammates_age[~np.eye(3, dtype=bool)], math.inf)


# --------------------------------------------------------------------------------------------
# Delay compensation
# --------------------------------------------------------------------------------------------

# 200 ms mean delay, 20 % loss, 0.05 m / 0.1 m/s noise on each message, target at 1.2 m/s.
HARD_LINK = LinkConfig(
    latency_mean=0.2, latency_jitter=0.05, loss=0.2, position_noise=0.05, velocity_noise=0.1
)
MATCHED = TrackerConfig(position_std=0.05, velocity_std=0.1)
P0, V = np.array([1.0, -2.0, 1.5]), 1.2 * np.array([0.8, 0.6, 0.0])


def _rms(e) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def test_kalman_compensates_delay_loss_and_noise():
    """Extrapolated filter estimate vs the newest raw message, held or extrapolated by itself.

    Bound 0.1 m: a single raw message already carries 0.05 m per axis = 0.087 m 3-D RMS of noise,
    so 0.1 m means delay (mean age of the newest message ~0.3 s = 0.36 m at 1.2 m/s) is compensated
    down to the noise floor. Measured over seeds 0-4: 0.062-0.070 m, raw hold 0.34-0.36 m, raw
    message extrapolated with its own velocity 0.095-0.102 m.
    """
    link = RadioLink(2, HARD_LINK, np.random.default_rng(0))
    bank = TrackBank(1, MATCHED)
    newest = None
    err_kf, err_hold, err_raw_cv = [], [], []
    for i in range(600):  # 60 s
        t = i * DT
        link.send(t, 0, 0, P0 + V * t, V)
        m = link.deliver(t)
        if len(m):
            bank.update(np.zeros(len(m), dtype=int), m.stamp, m.pos, m.vel)
            j = int(np.argmax(m.stamp))
            if newest is None or m.stamp[j] > newest[0]:
                newest = (m.stamp[j], m.pos[j], m.vel[j])
        if t >= 2.0:  # after convergence
            truth = P0 + V * t
            pos, _, valid = bank.predict_to(t)
            assert valid[0]
            err_kf.append(np.linalg.norm(pos[0] - truth))
            err_hold.append(np.linalg.norm(newest[1] - truth))
            err_raw_cv.append(np.linalg.norm(newest[1] + newest[2] * (t - newest[0]) - truth))
    kf, hold, raw_cv = _rms(err_kf), _rms(err_hold), _rms(err_raw_cv)
    assert kf < 0.1, kf
    assert kf < 0.3 * hold, (kf, hold)
    assert kf < 0.8 * raw_cv, (kf, raw_cv)
    assert bank.out_of_sequence[0] > 0  # the jitter did reorder messages, and they were dropped


def test_relayed_evader_estimate_is_delay_compensated():
    """Pursuer 0 sees the evader; pursuers 1 and 2 only hear of it over the hard link."""
    est = SharedStateEstimator(3, HARD_LINK, MATCHED, np.random.default_rng(5))
    own = np.zeros((3, 6))
    errors = []
    for i in range(1, 601):
        t = i * DT
        evader = np.concatenate([P0 + V * t, V])
        out = est.step(t, own, evader, np.array([True, False, False]))
        if t >= 2.0:
            assert out.evader_valid.all()
            errors.append(np.linalg.norm(out.evader[:, :3] - evader[:3], axis=1))
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    assert rms[0] < 0.01  # the observer's own, undelayed, noise-free observation
    assert np.all(rms[1:] < 0.1), rms


def test_observer_ignores_relays_and_non_observers_fuse_them():
    est = SharedStateEstimator(
        3, LinkConfig(loss=0.0, latency_jitter=0.0), TrackerConfig(), np.random.default_rng(0)
    )
    own = np.zeros((3, 6))
    for i in range(1, 5):
        evader = np.array([1.0, 2.0, 3.0, 0.0, 0.0, 0.0])
        out = est.step(
            i * DT,
            own,
            np.stack([evader, evader + [1, 1, 1, 0, 0, 0], evader]),
            np.array([True, True, False]),
        )
    # Observers 0 and 1 hold their own observations exactly (first measurement, then identical ones).
    np.testing.assert_allclose(out.evader[0], [1.0, 2.0, 3.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out.evader[1], [2.0, 3.0, 4.0, 0.0, 0.0, 0.0], atol=1e-12)
    # Pursuer 2 fuses both relays: strictly between them.
    assert np.all((out.evader[2, :3] > out.evader[0, :3]) & (out.evader[2, :3] < out.evader[1, :3]))
    assert est.bank.out_of_sequence.sum() == 0


def test_link_noise_hits_transmitted_states_only():
    link = LinkConfig(loss=0.0, position_noise=0.5, velocity_noise=0.5)
    est = SharedStateEstimator(3, link, TrackerConfig(), np.random.default_rng(0))
    own = np.arange(18.0).reshape(3, 6)
    evader = np.array([1.0, 2.0, 3.0, 0.0, 0.0, 0.0])
    for i in range(1, 4):
        out = est.step(i * DT, own, evader, np.array([True, False, False]))
    np.testing.assert_array_equal(out.teammates[np.arange(3), np.arange(3)], own)
    np.testing.assert_allclose(out.evader[0], evader, atol=1e-12)  # the observer's own copy is clean
    assert np.abs(out.evader[1:] - evader).max() > 0.05  # relays carry the sender's noise
    assert np.abs(out.teammates[0, 1] - own[1]).max() > 0.05


# --------------------------------------------------------------------------------------------
# Input errors
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cls", "field", "value"),
    [
        (LinkConfig, "latency_mean", -0.01),
        (LinkConfig, "latency_jitter", math.nan),
        (LinkConfig, "loss", 1.5),
        (LinkConfig, "loss", "0.1"),
        (LinkConfig, "send_rate_hz", 0.0),
        (LinkConfig, "position_noise", -1.0),
        (LinkConfig, "velocity_noise", math.inf),
        (LinkConfig, "enabled", "yes"),
        (TrackerConfig, "accel_std", -1.0),
        (TrackerConfig, "position_std", 0.0),
        (TrackerConfig, "velocity_std", True),
        (TrackerConfig, "initial_position_std", -0.1),
        (TrackerConfig, "initial_velocity_std", math.nan),
        (TrackerConfig, "max_age", 0.0),
    ],
)
def test_config_validation_names_field_and_value(cls, field, value):
    with pytest.raises(ConfigError, match=rf"^{cls.__name__}\.{field} must be .+, got ") as info:
        cls(**{field: value})
    assert repr(value) in str(info.value)


def test_config_accepts_unbounded_rate_and_age_and_numpy_bool():
    assert LinkConfig(send_rate_hz=math.inf, enabled=np.bool_(False)).send_rate_hz == math.inf
    assert TrackerConfig(max_age=math.inf).max_age == math.inf
    for owner, make in (
        ("RadioLink.num_nodes", lambda: RadioLink(0, LinkConfig(), np.random.default_rng(0))),
        ("TrackBank.num_tracks", lambda: TrackBank(True, TrackerConfig())),
    ):
        with pytest.raises(ConfigError, match=rf"^{owner} must be an integer >= 1, got "):
            make()


def test_estimator_rejects_bad_input():
    est = SharedStateEstimator(2, LinkConfig(), TrackerConfig(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="shape"):
        est.step(0.1, np.zeros((3, 6)))
    bad = np.zeros((2, 6))
    bad[1, 2] = math.nan
    with pytest.raises(ValueError, match=r"not finite for pursuers \[1\]"):
        est.step(0.1, bad)
    with pytest.raises(ValueError, match="evader_state must be given"):
        est.step(0.1, np.zeros((2, 6)), None, True)
    est.step(0.1, np.zeros((2, 6)))
    with pytest.raises(ValueError, match="must exceed"):
        est.step(0.1, np.zeros((2, 6)))
    with pytest.raises(ValueError, match="not finite"):
        TrackBank(2, TrackerConfig()).update([1], 0.0, [[math.inf, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"track_ids must lie in \[0, 1\], got \[2\]"):
        TrackBank(2, TrackerConfig()).update([2], 0.0, [[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    link = RadioLink(2, LinkConfig(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="senders"):
        link.send(0.0, 2, 0, np.zeros(3), np.zeros(3))
    link.send(1.0, 0, 0, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="earlier"):
        link.send(0.5, 0, 0, np.zeros(3), np.zeros(3))
