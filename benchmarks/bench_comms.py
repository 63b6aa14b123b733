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


def _scenario(n: int, steps: int, observers: int, seed: int):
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


def _time_estimator(n, steps, observers, seed, warmup):
    est = SharedStateEstimator(n, LinkConfig(), TrackerConfig(), np.random.default_rng(seed))
    own, evader, mask = _scenario(n, steps + warmup, observers, seed)
    batches = []
    update = est.bank._update

    def recording(ids, s, z):  # the measurement batches, for the filter-only comparison
        batches.append((ids.copy(), s.copy(), z.copy()))
        return update(ids, s, z)

    for i in range(warmup):
        est.step((i + 1) * DT, own[i], evader[i], mask[i])
    est.bank._update = recording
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
    # Subtract the recording wrapper's copies: time them alone on the same batches.
    t0 = clock()
    for ids, s, z in batches:
        ids.copy(), s.copy(), z.copy()
    overhead = (clock() - t0) / steps
    return (times - overhead) / 1e3, batches, est.bank.num_tracks, (warmup + 1) * DT


def _time_filters(batches, num_tracks, t_start, cfg: TrackerConfig):
    """µs per step to fuse the recorded batches and extrapolate all tracks: TrackBank vs filterpy."""
    bank = TrackBank(num_tracks, cfg)
    clock = time.perf_counter_ns
    gc.disable()
    t0 = clock()
    for k, (ids, s, z) in enumerate(batches):
        bank._update(ids, s, z)
        bank._predict(t_start + k * DT)
    batch_us = (clock() - t0) / len(batches) / 1e3

    kfs, stamp = [], np.full(num_tracks, -np.inf)
    for _ in range(num_tracks):
        kf = KalmanFilter(dim_x=6, dim_z=6)
        kf.H, kf.R = np.eye(6), bank.R
        kfs.append(kf)
    f = np.eye(6)
    t0 = clock()
    for k, (ids, s, z) in enumerate(batches):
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
        t = t_start + k * DT
        [kf.x[:3] + (t - st) * kf.x[3:] for kf, st in zip(kfs, stamp, strict=True) if st > -np.inf]
    filterpy_us = (clock() - t0) / len(batches) / 1e3
    gc.enable()
    return batch_us, filterpy_us


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pursuers", type=int, nargs="+", default=[2, 4], help="team sizes (default: 2 4)")
    ap.add_argument(
        "--observers",
        nargs="+",
        default=["0", "1", "all"],
        help="how many pursuers observe the evader every step: integers or 'all' (default: 0 1 all)",
    )
    ap.add_argument("--steps", type=int, default=3000, help="timed control steps per row (default: 3000)")
    ap.add_argument("--warmup", type=int, default=200, help="untimed steps first (default: 200)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if min(args.pursuers) < 1 or args.steps < 10 or args.warmup < 0:
        ap.error("--pursuers must be >= 1, --steps >= 10 and --warmup >= 0")
    rows = []
    for n in args.pursuers:
        for spec in args.observers:
            if spec != "all" and not spec.isdigit():
                ap.error(f"--observers {spec!r}: expected an integer or 'all'")
            obs = n if spec == "all" else int(spec)
            if obs > n:
                continue
            times, batches, tracks, t_start = _time_estimator(n, args.steps, obs, args.seed, args.warmup)
            batch_us, filterpy_us = _time_filters(batches, tracks, t_start, TrackerConfig())
            rows.append((n, obs, tracks, *np.percentile(times, [50, 90]), batch_us, filterpy_us))
    print(
        "| pursuers | observers | tracks | step median µs | step p90 µs | filter µs: TrackBank | filterpy objects | ratio |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for n, obs, tracks, med, p90, b, fp in rows:
        print(f"| {n} | {obs} | {tracks} | {med:.1f} | {p90:.1f} | {b:.1f} | {fp:.1f} | {fp / b:.1f}x |")


if __name__ == "__main__":
    main()
