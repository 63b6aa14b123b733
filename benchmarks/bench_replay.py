"""Log replay speed: frames per second for 2 pursuers' clouds, against real time (10 Hz).

    python benchmarks/bench_replay.py [--points 20000] [--frames 100] [--odom-hz 100] [--cpu 0]
        [--compression zstd|none]

The issue-14 row: ``--points 130000 --compression none`` (a 128-beam scan, 130k points, as a rosbag2
MCAP recorder writes it by default, uncompressed) and ``--compression zstd`` (chunk-compressed).

Writes a synthetic flight log first (chunked zstd MCAP as the recorder writes it: per pursuer a
Mid-360-like body-frame cloud per frame with x y z intensity tag line, odometry of both pursuers and
the evader at ``--odom-hz``), then times, in the same run:

* ``index``: opening the log and building the frame index (odometry arrays, cloud stamps);
* ``frames``: streaming the aligned frames alone (MCAP decompression + PointCloud2 decoding);
* ``decompression alone``: every compressed chunk decompressed once and nothing else (the floor of
  a compressed log: zstd at about 0.6 GB/s here is 5 ms per 130k-point cloud);
* ``replay``: the whole ``replay_log`` (frames + Kalman fusion + injected wall + PSTO + policy), with the
  policy the replay would use by default (shipped, else the untrained actor) and its default of one
  torch thread; the log's opening and indexing are included (the real-time multiple is over the whole).

Real time is the policy rate: 10 frames per second. The machine is shared, so the row also gives the
replay's speed as a multiple of real time measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from common import random_cloud


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--points", type=int, default=20_000, help="points per cloud")
    p.add_argument("--frames", type=int, default=100, help="policy frames (10 Hz) in the log")
    p.add_argument("--odom-hz", type=float, default=100.0, help="odometry rate of every drone")
    p.add_argument("--cpu", type=int, default=None, help="core to pin the process to")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd", help="MCAP chunks")
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args()


def write_log(path: Path, args: argparse.Namespace) -> None:
    from psto_mj.geometry import yaw_quat
    from psto_mj.sim2real.logio import LogWriter
    from psto_mj.sim2real.recorder import cloud_fields

    rng = np.random.default_rng(args.seed)
    t0, odt = 1_700_000_000.0, 1.0 / args.odom_hz
    with LogWriter(path, compression=args.compression) as w:
        for k in range(int(round(args.frames * 0.1 * args.odom_hz)) + 1):
            t = k * odt
            for d in (0, 1, 2):
                a = 0.2 * t + 2.1 * d
                p = np.array([3 * np.cos(a), 3 * np.sin(a), 1.0])
                v = np.array([-0.6 * np.sin(a), 0.6 * np.cos(a), 0.0])
                w.write_odometry(d, t0 + t, p, yaw_quat(a), v, log_time=t0 + t + 0.05)
            if k % max(1, int(round(0.1 * args.odom_hz))) == 0:
                for d in (0, 1):
                    pts = random_cloud(rng, args.points, (-7.0, 52.0))
                    w.write_cloud(d, t0 + t, pts, log_time=t0 + t + 0.02, extra_fields=cloud_fields(pts))


def decompression_floor(log_path: Path) -> float:
    """Seconds to decompress every compressed chunk of the log once, nothing else: what no replay of
    it can go below on one core (0 for an uncompressed log)."""
    import mmap

    from psto_mj.sim2real.mcap_reader import McapFile, _ChunkHead, _unpack

    total = 0.0
    for path in sorted(log_path.glob("*.mcap")):
        f = McapFile(path)
        with path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            t = time.perf_counter()
            for unit in f.units:
                if isinstance(unit, _ChunkHead) and unit.compression:
                    _unpack(mm, unit, check_crc=False)
            total += time.perf_counter() - t
    return total


def main() -> None:
    args = _parse()
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})

    from psto_mj.sim2real.frames import FrameStream
    from psto_mj.sim2real.logio import open_log
    from psto_mj.sim2real.replay import load_policy, replay_log

    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / "bench"
        t = time.perf_counter()
        write_log(log_path, args)
        size = sum(f.stat().st_size for f in log_path.iterdir()) / 1e6
        took = time.perf_counter() - t
        print(
            f"log: {args.frames} frames, {args.points} points/cloud, {size:.1f} MB (written in {took:.1f} s)"
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the untrained actor's warning
            policy = load_policy()
            replay_log(log_path, [0, 1], 2, policy)  # warm-up: numba caches, ONNX/torch first calls
            t = time.perf_counter()
            frames = FrameStream(open_log(log_path), [0, 1], 2)
            t_index = time.perf_counter() - t
            t = time.perf_counter()
            count = sum(1 for _ in frames)
            t_frames = time.perf_counter() - t
            t = time.perf_counter()
            result = replay_log(log_path, [0, 1], 2, policy)
            t_replay = time.perf_counter() - t
            t_floor = decompression_floor(log_path)
    assert len(result) == count
    fps = count / t_replay
    print(f"index {t_index:.2f} s, frames {count / t_frames:.1f} frames/s, replay {fps:.1f} frames/s")
    header = ["points", "chunks", "pursuers", "frames", "index (s)", "frames only (frames/s)"]
    header += ["replay (frames/s)", "ms/frame", "x real time (10 Hz)", "decompression alone (ms/frame)"]
    row = [str(args.points), args.compression, "2", str(count), f"{t_index:.2f}", f"{count / t_frames:.1f}"]
    row += [f"{fps:.1f}"]
    row += [f"{1e3 * t_replay / count:.1f}", f"{fps / 10.0:.1f}", f"{1e3 * t_floor / count:.1f}"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
