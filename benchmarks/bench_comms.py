"""Cost of one control step of the shared-state estimator (radio link + Kalman filters).

Times ``SharedStateEstimator.step`` per call (median and p90 over many steps) for each team size
and number of pursuers that observe the evader, on the default link (50 ms, 20 ms jitter, 5 %
loss, 10 Hz). As a same-run comparison, the Kalman part of those steps (the very measurement
batches the estimator fused, recorded) is replayed through ``TrackBank`` and through one
``filterpy.kalman.KalmanFilter`` object per track.

    python benchmarks/bench_comms.py                      # 2 and 4 pursuers, 0 / 1 / all observers
    python benchmarks/bench_comms.py --pursuers 4 --observers 1 --steps 5000
"""

from __future__ import annotations

import argparse
import gc
import math
import time

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from psto_mj.comms import LinkConfig, SharedStateEstimator, TrackBank, TrackerConfig

DT = 0.1


def _scenario(n: int, steps: int, observers: int):
    """Own states (steps, n, 6), evader states (steps, 6) and observer masks (steps, n)."""
    t = (np.arange(steps) + 1)[:, None] * DT
    phase = np.arange(n)[None] * 2 * math.pi / n
    own = np.zeros((steps, n, 6))
    own[..., 0], own[..., 1], own[..., 2] = 3 * np.cos(0.2 * t + phase), 3 * np.sin(0.2 * t + phase), 1.5
    own[..., 3], own[..., 4] = -0.6 * np.sin(0.2 * t + phase), 0.6 * np.cos(0.2 * t + phase)
    evader = np.zeros((steps, 6))
    evader[:, 0], evader[:, 3] = 1.2 * t[:, 0], 1.2
    mask = np.zeros((steps, n), dtype=bool)
    mask[:, :observers] = True
    return own, evader, mask


def _run(n, steps, observers, seed, warmup, record: bool):
    """Step an estimator through the scenario; µs per timed step, or the fused measurement batches."""
    est = SharedStateEstimator(n, LinkConfig(), TrackerConfig(), np.random.default_rng(seed))
    own, evader, mask = _scenario(n, steps + warmup, observers)
    for i in range(warmup):
        est.step((i + 1) * DT, own[i], evader[i], mask[i])
    batches = []
    if record:  # same seed, so the same batches the timed run fused
        update = est.bank.update_unchecked

        def recording(ids, s, z):
            batches.append((ids.copy(), s.copy(), z.copy()))
            return update(ids, s, z)

        est.bank.update_unchecked = recording  # the estimator fuses through this method
    times = np.empty(steps)
    clock = time.perf_counter_ns
    gc.disable()
    try:
        for k in range(steps):
            i = warmup + k
            t0 = clock()
            est.step((i + 1) * DT, own[i], evader[i], mask[i])
            times[k] = clock() - t0
    finally:
        gc.enable()
    return times / 1e3, batches, est.bank.num_tracks, (warmup + 1) * DT


def _time_filters(batches, num_tracks, t_start, cfg: TrackerConfig):
    """Median µs per step to fuse the recorded batches and extrapolate every track to the step
    time: TrackBank, then one filterpy KalmanFilter per track (same F, Q, H, R; same results)."""
    bank = TrackBank(num_tracks, cfg)
    kfs, stamp = [], np.full(num_tracks, -np.inf)
    for _ in range(num_tracks):
        kf = KalmanFilter(dim_x=6, dim_z=6)
        kf.H, kf.R = np.eye(6), bank.R
        kfs.append(kf)
    f = np.eye(6)

    def filterpy_step(ids, s, z, t):
        for i, si, zi in zip(ids.tolist(), s.tolist(), z, strict=True):
            kf = kfs[i]
            if stamp[i] == -np.inf:
                kf.x, kf.P = zi.copy(), bank.P0
            elif si >= stamp[i]:
                dt = si - stamp[i]
                f[:3, 3:] = dt * np.eye(3)
                kf.predict(
                    F=f, Q=Q_discrete_white_noise(2, dt, cfg.accel_std**2, block_size=3, order_by_dim=False)
                )
                kf.update(zi)
            else:
                continue
            stamp[i] = si
        return [kf.x[:3] + (t - st) * kf.x[3:] for kf, st in zip(kfs, stamp, strict=True) if st > -np.inf]

    def bank_step(ids, s, z, t):
        bank.update_unchecked(ids, s, z)
        return bank.extrapolate(t)

    clock = time.perf_counter_ns
    medians = []
    gc.disable()
    try:
        for fn in (bank_step, filterpy_step):
            times = np.empty(len(batches))
            for k, (ids, s, z) in enumerate(batches):
                t0 = clock()
                fn(ids, s, z, t_start + k * DT)
                times[k] = clock() - t0
            medians.append(float(np.median(times)) / 1e3)
    finally:
        gc.enable()
    np.testing.assert_allclose(
        bank.x[stamp > -np.inf], [kf.x for kf, st in zip(kfs, stamp) if st > -np.inf], atol=1e-9
    )
    return medians


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pursuers", type=int, nargs="+", default=[2, 4], help="team sizes (default: 2 4)")
    ap.add_argument(
        "--observers",
        nargs="+",
        default=["0", "1", "2", "all"],
        help="how many pursuers observe the evader every step: integers or 'all' (default: 0 1 2 all)",
    )
    ap.add_argument("--steps", type=int, default=3000, help="timed control steps per row (default: 3000)")
    ap.add_argument("--warmup", type=int, default=200, help="untimed steps first (default: 200)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if min(args.pursuers) < 1 or args.steps < 10 or args.warmup < 0:
        ap.error("--pursuers must be >= 1, --steps >= 10 and --warmup >= 0")
    bad = [spec for spec in args.observers if spec != "all" and not spec.isdigit()]
    if bad:
        ap.error(f"--observers {bad[0]!r}: expected an integer or 'all'")
    rows = []
    for n in args.pursuers:
        counts = {n if spec == "all" else int(spec) for spec in args.observers}
        for obs in sorted(c for c in counts if c <= n):
            times, _, tracks, t_start = _run(n, args.steps, obs, args.seed, args.warmup, record=False)
            _, batches, _, _ = _run(n, args.steps, obs, args.seed, args.warmup, record=True)
            batch_us, filterpy_us = _time_filters(batches, tracks, t_start, TrackerConfig())
            rows.append((n, obs, tracks, *np.percentile(times, [50, 90]), batch_us, filterpy_us))
    print(
        "| pursuers | observers | tracks | step median µs | step p90 µs | filters median µs: TrackBank "
        "| filterpy objects | ratio |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for n, obs, tracks, med, p90, b, fp in rows:
        print(f"| {n} | {obs} | {tracks} | {med:.1f} | {p90:.1f} | {b:.1f} | {fp:.1f} | {fp / b:.1f}x |")


if __name__ == "__main__":
    main()
