"""Replay a flight log through the simulator's encoder and policy (schema: docs/log_schema.md).

    python -m psto_mj.sim2real.replay LOG --pursuers 0,1 --evader 2 [--policy PATH]
        [--arena-radius 9.0 --arena-center X,Y | --no-boundary] --out OUT.npz [--rrd OUT.rrd]
        [--fusion kalman|ideal] [--predictor cv|lstm] [--lidar-offset X,Y,Z] [--strict] [--quiet]

Per policy-rate frame (:mod:`psto_mj.sim2real.frames` says how the log is aligned):

1. the logged teammate and evader messages that arrived by now go into the simulator's filters
   through :meth:`psto_mj.comms.SharedStateEstimator.fuse` -- ``kalman`` (default) runs the same
   constant-velocity Kalman filters as a simulated lossy link, ``ideal`` the exact-state rule of an
   ideal link (use it for logs the recorder wrote from an ideal-link episode);
2. the virtual circular boundary (the paper's 9 m wall) is cast with the simulated LiDAR's ray pattern
   (:func:`psto_mj.tasks.lidar.grid_pattern`) rotated by the drone's attitude, against the arena's wall
   polygon (:func:`psto_mj.perception.boundary.cast_boundary`, without floor: a real cloud has the
   real floor), and
   the hits are added to the cloud as artificial points, so the wall looks as in simulation;
3. :class:`psto_mj.perception.pipeline.IntentEncoder` (effective evader position, predictor, teammate
   extrapolation, :func:`psto_mj.perception.psto.encode_batch`) makes the PSTO,
   :func:`psto_mj.perception.pipeline.proprio_vector` the proprioception (its previous action is the
   replay's own previous command), and the policy acts.

World positions are moved into the arena frame (arena centre at the origin) first, as the simulator's
arena is centred on its world origin (the LSTM predictor's features assume that). The replay adds no
noise. Output npz: ``t`` (T,) absolute frame times (s), ``psto`` (T, P, 2, 6, 120), ``proprio`` (T, P, 12),
``action`` (T, P, 2) (the policy's output), plus ``t_ns``, ``command`` (the speed-limited action the drone
would fly), ``valid`` (T, P), ``evader_observed`` (T, P), ``cloud_age`` / ``odom_age`` (T, P), ``pursuers``,
``evader`` and ``info`` (JSON). Rows of pursuers that cannot be replayed are NaN.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from psto_mj.cli import flag_error
from psto_mj.comms import LinkConfig, SharedStateEstimator, TrackerConfig
from psto_mj.control.controllers import clip_speed
from psto_mj.geometry import quat_to_mat
from psto_mj.perception.boundary import cast_boundary
from psto_mj.perception.pipeline import IntentEncoder, proprio_vector
from psto_mj.sim2real.frames import Frame, FrameConfig, FrameStream
from psto_mj.sim2real.logio import FlightLog, LogFormatError, open_log
from psto_mj.tasks.config import ArenaConfig, TaskConfig
from psto_mj.tasks.lidar import LIDAR_OFFSET, LidarConfig, grid_pattern
from psto_mj.validation import check_positive, check_vector

__all__ = ["Boundary", "ReplayResult", "boundary_points", "load_policy", "main", "replay_log"]

FUSIONS = ("kalman", "ideal")


@dataclass(frozen=True)
class Boundary:
    """The virtual arena wall: the simulated arena's polygon, in the log's world frame."""

    radius: float = ArenaConfig.radius
    center: tuple[float, float] = (0.0, 0.0)
    segments: int = ArenaConfig.wall_segments
    height: float = ArenaConfig.wall_height
    """The wall spans z in [0, height] of the log's world frame (Swarm-LIO: z = 0 near take-off)."""

    def __post_init__(self) -> None:
        check_positive("Boundary", ("radius", self.radius))
        check_vector("Boundary", "center", self.center, 2)


def boundary_points(
    origin: np.ndarray,
    quat: np.ndarray,
    boundary: Boundary,
    directions: np.ndarray,
    r_max: float = LidarConfig.r_max,
) -> np.ndarray:
    """Sensor-frame (M, 3) float32 points where the rays ``directions`` (R, 3, sensor frame) from a
    LiDAR at ``origin`` (world) with attitude ``quat`` hit the wall within ``r_max``."""
    rot = quat_to_mat(quat)
    world_dirs = directions @ rot.T
    ranges = cast_boundary(
        origin, world_dirs, boundary.radius, boundary.segments, boundary.height, boundary.center, floor=False
    )
    hit = ranges < r_max
    return (directions[hit] * ranges[hit, None]).astype(np.float32)


def load_policy(path: str | Path | None = None) -> Any:
    """A :class:`~psto_mj.policies.learned.LearnedPolicy`: ``path``, else the shipped policy, else (until
    one ships) an untrained actor from seed 0, which warns."""
    from psto_mj.policies.learned import LearnedPolicy, shipped_policy_path

    if path is not None:
        return LearnedPolicy(path)
    if shipped_policy_path().is_file():
        return LearnedPolicy()
    return LearnedPolicy.untrained(0)


@dataclass
class ReplayResult:
    """What :func:`replay_log` produced; arrays are indexed (frame, pursuer, ...)."""

    t: np.ndarray
    t_ns: np.ndarray
    psto: np.ndarray
    proprio: np.ndarray
    action: np.ndarray
    command: np.ndarray
    valid: np.ndarray
    evader_observed: np.ndarray
    cloud_age: np.ndarray
    odom_age: np.ndarray
    pursuers: tuple[int, ...]
    evader: int
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def save(self, path: str | Path) -> Path:
        """Write the npz (atomically, so a crash never leaves half a file)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: v for k, v in asdict(self).items() if isinstance(v, np.ndarray)}
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(
            tmp, **arrays, pursuers=np.array(self.pursuers), evader=np.array(self.evader),
            info=np.array(json.dumps(self.info)),
        )  # fmt: skip
        tmp.replace(path)
        return path


def replay_log(
    log: str | Path | FlightLog,
    pursuers: Sequence[int],
    evader: int,
    policy: Any = None,
    *,
    boundary: Boundary | None = Boundary(),  # noqa: B008 -- frozen, so a shared default is safe
    fusion: str = "kalman",
    predictor: str | None = None,
    lidar_offset: Sequence[float] = tuple(LIDAR_OFFSET.tolist()),
    rate_hz: float | None = None,
    evader_range: float = LidarConfig.r_max,
    tracker: TrackerConfig | None = None,
    rrd: str | Path | None = None,
    progress: bool = False,
    strict: bool = False,
) -> ReplayResult:
    """Replay ``log`` for the team ``pursuers`` against ``evader`` (see the module docstring).

    ``policy``: a LearnedPolicy (or anything with ``act_arrays``, ``psto`` and ``max_speed``), a policy
    file, or None for :func:`load_policy`'s default. ``predictor``: ``cv`` or ``lstm``; None takes the
    one the policy was trained with when its checkpoint says, else the simulator's default
    (``TaskConfig.predictor``).
    ``rate_hz`` defaults to the policy's rate, 1 / ``policy.psto.step_dt`` (its predictions are in policy
    steps). ``boundary=None`` injects no wall. Raises LogFormatError for unusable logs, ValueError for
    bad arguments.
    """
    if fusion not in FUSIONS:
        raise ValueError(f"fusion must be one of {FUSIONS}, got {fusion!r}")
    log = log if isinstance(log, FlightLog) else open_log(log, strict=strict)
    if policy is None or isinstance(policy, (str, Path)):
        policy = load_policy(policy)
    trained_with = (getattr(policy, "meta", {}).get("task") or {}).get("predictor")
    predictor = predictor or trained_with or TaskConfig.predictor
    psto_cfg = policy.psto
    rate_hz = 1.0 / psto_cfg.step_dt if rate_hz is None else float(rate_hz)
    if abs(rate_hz * psto_cfg.step_dt - 1.0) > 1e-9:
        raise ValueError(f"rate_hz={rate_hz} does not match the policy's step_dt={psto_cfg.step_dt} s")
    cfg = FrameConfig(rate_hz, tuple(float(x) for x in lidar_offset), evader_range)  # type: ignore[arg-type]
    frames = FrameStream(log, pursuers, evader, cfg, strict=strict)
    n, total = len(frames.pursuers), len(frames)
    encoder = IntentEncoder(n, psto_cfg, predictor)
    link = LinkConfig(enabled=fusion == "kalman")
    estimator = SharedStateEstimator(n, link, tracker or TrackerConfig(), np.random.default_rng(0))
    directions = grid_pattern(LidarConfig())
    shift = np.array([*(boundary.center if boundary else (0.0, 0.0)), 0.0])
    arena = Boundary(boundary.radius, (0.0, 0.0), boundary.segments, boundary.height) if boundary else None

    shape = (total, n)
    out = ReplayResult(
        t=frames.times_ns / 1e9,
        t_ns=frames.times_ns,
        psto=np.full((*shape, *psto_cfg.shape), np.nan, np.float32),
        proprio=np.full((*shape, 12), np.nan, np.float32),
        action=np.full((*shape, 2), np.nan),
        command=np.full((*shape, 2), np.nan),
        valid=np.zeros(shape, bool),
        evader_observed=np.zeros(shape, bool),
        cloud_age=np.full(shape, np.inf),
        odom_age=np.full(shape, np.inf),
        pursuers=frames.pursuers,
        evader=frames.evader,
    )
    out.info = {
        "log": str(log.path),
        "policy": str(getattr(policy, "path", None) or "untrained actor, seed 0"),
        "fusion": fusion,
        "predictor": predictor,
        "boundary": asdict(boundary) if boundary else None,
        "lidar_offset": list(cfg.lidar_offset),
        "rate_hz": rate_hz,
        "replayed": frames.replayed.tolist(),
    }
    viz = None
    if rrd is not None:
        from psto_mj.viz.recording import ReplayRerun

        viz = ReplayRerun(rrd, frames.pursuers, frames.evader, psto_cfg, arena)
    from tqdm import tqdm

    prev = np.zeros((n, 2))
    try:
        for frame in tqdm(frames, total=total, desc="replay", unit="frame", disable=not progress):
            row = _step(frame, shift, arena, directions, estimator, encoder, policy, prev, n)
            psto, proprio, action, command, ok, evader_world, clouds = row
            k = frame.index
            out.psto[k, ok], out.proprio[k, ok] = psto[ok], proprio[ok]
            out.action[k, ok], out.command[k, ok] = action[ok], command[ok]
            out.valid[k], out.evader_observed[k] = ok, frame.evader_observed
            out.cloud_age[k], out.odom_age[k] = frame.cloud_age, frame.odom_age
            prev = np.where(ok[:, None], command, 0.0)
            if viz is not None:
                viz.log_frame(frame, shift, clouds, psto, action, ok, evader_world)
    finally:
        if viz is not None:
            viz.close()
    return out


def _step(
    frame: Frame,
    shift: np.ndarray,
    arena: Boundary | None,
    directions: np.ndarray,
    estimator: SharedStateEstimator,
    encoder: IntentEncoder,
    policy: Any,
    prev: np.ndarray,
    n: int,
) -> tuple[np.ndarray, ...]:
    """One frame: fuse, inject the wall, encode, act; also returns the clouds encoded."""
    pos, origin = frame.pos - shift, frame.origin - shift
    m = frame.messages
    # Every pursuer but the subject receives each message (one receive time per message in a log).
    fan = np.arange(n)[None, :] != m.subject[:, None]  # (M, n), message-major: arrival order per track
    msg_of, receiver = np.nonzero(fan)
    est = estimator.fuse(
        frame.t,
        np.hstack([pos, frame.vel]) * frame.known[:, None],
        receiver,
        m.subject[msg_of],
        m.stamp[msg_of],
        m.pos[msg_of] - shift,
        m.vel[msg_of],
    )
    clouds = list(frame.clouds)
    if arena is not None:
        for i in np.flatnonzero(frame.replayed):
            wall = boundary_points(origin[i], frame.quat[i], arena, directions)
            clouds[i] = np.concatenate([clouds[i], wall]) if clouds[i].size else wall
    psto, evader_world = encoder.step(clouds, origin, frame.quat, est)
    proprio = proprio_vector(frame.quat, frame.vel, frame.omega, prev)
    action = np.asarray(policy.act_arrays(psto, proprio), np.float64)
    command = clip_speed(action, float(policy.max_speed))
    return psto, proprio, action, command, frame.replayed & frame.known, evader_world, clouds


# ================================================================================================
# CLI
# ================================================================================================


def _ids(text: str) -> list[int]:
    try:
        ids = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated drone ids like 0,1, got {text!r}"
        ) from None
    if not ids or min(ids) < 0:
        raise argparse.ArgumentTypeError(f"expected non-negative drone ids like 0,1, got {text!r}")
    return ids


def _floats(count: int):
    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(x) for x in text.split(","))
        except ValueError:
            vals = ()
        if len(vals) != count or not np.isfinite(vals).all():
            raise argparse.ArgumentTypeError(f"expected {count} comma-separated numbers, got {text!r}")
        return vals

    return parse


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m psto_mj.sim2real.replay",
        description="Replay a flight log through the simulator's PSTO encoder and policy.",
    )
    p.add_argument("log", help="rosbag2 folder, .mcap file or ROS 1 .bag")
    p.add_argument("--pursuers", type=_ids, required=True, help="pursuer drone ids, e.g. 0,1")
    p.add_argument("--evader", type=int, required=True, help="evader drone id")
    p.add_argument("--policy", default=None, help="policy .pt/.onnx (default: the shipped policy)")
    p.add_argument(
        "--arena-radius", type=float, default=None, help=f"virtual boundary radius, m ({ArenaConfig.radius})"
    )
    p.add_argument("--arena-center", type=_floats(2), default=None, help="boundary centre X,Y (0,0)")
    p.add_argument("--no-boundary", action="store_true", help="inject no virtual boundary")
    p.add_argument("--out", required=True, help="output .npz")
    p.add_argument("--rrd", default=None, help="also write a rerun recording")
    p.add_argument("--fusion", choices=FUSIONS, default="kalman", help="message fusion (default: kalman)")
    p.add_argument(
        "--predictor", choices=("cv", "lstm"), default=None,
        help="evader predictor (default: the policy's training one, else the simulator's default)",
    )  # fmt: skip
    p.add_argument(
        "--lidar-offset", type=_floats(3), default=tuple(LIDAR_OFFSET.tolist()),
        help="LiDAR origin in the odometry body frame, X,Y,Z m (default: 0,0,0.09)",
    )  # fmt: skip
    p.add_argument("--strict", action="store_true", help="refuse damaged logs and missing pursuers")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"warning: {category.__name__}: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; exit 2 with one line on stderr for bad arguments or an unusable log."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.no_boundary and (args.arena_radius is not None or args.arena_center is not None):
        parser.error("--no-boundary excludes --arena-radius and --arena-center")
    if args.evader in args.pursuers:
        parser.error(f"--evader {args.evader} is also listed in --pursuers")
    shown = warnings.showwarning
    warnings.showwarning = _show_warning  # one line per warning, no source line
    try:
        boundary = None
        if not args.no_boundary:
            try:
                boundary = Boundary(
                    radius=ArenaConfig.radius if args.arena_radius is None else args.arena_radius,
                    center=args.arena_center or (0.0, 0.0),
                )
            except ValueError as err:
                flags = {"radius": "--arena-radius", "center": "--arena-center"}
                raise ValueError(flag_error(err, "Boundary", flags)) from err
        result = replay_log(
            args.log, args.pursuers, args.evader, args.policy, boundary=boundary, fusion=args.fusion,
            predictor=args.predictor, lidar_offset=args.lidar_offset, rrd=args.rrd,
            progress=not args.quiet and sys.stderr.isatty(), strict=args.strict,
        )  # fmt: skip
        result.save(args.out)
    except (LogFormatError, OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except Exception as err:  # noqa: BLE001 -- a bug still gets one line, not a traceback
        print(f"error: unexpected {type(err).__name__}: {err} (please report)", file=sys.stderr)
        return 2
    finally:
        warnings.showwarning = shown
    ok = result.valid.any(axis=0)
    span = f"{result.t[-1] - result.t[0]:.1f} s" if len(result) else "0 s"
    print(
        f"{args.out}: {len(result)} frames ({span}), pursuers "
        f"{','.join(str(p) for p, v in zip(result.pursuers, ok) if v)} replayed, evader observed in "
        f"{int(result.evader_observed.any(axis=1).sum())} frames" + (f", {args.rrd}" if args.rrd else "")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
