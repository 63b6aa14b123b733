"""Replay flight logs through the simulator's encoder and policy (schema: docs/log_schema.md).

    python -m psto_mj.sim2real.replay LOG [LOG ...] --pursuers 0,1 [--evader 2]
        [--topics swarm-lio2-sim|swarm-lio2|marsim|fast-lio|FILE.yaml] [--twist-frame world|body|auto]
        [--lidar-offset X,Y,Z[,ROLL,PITCH,YAW] | --extrinsics-from-tf] [--align-clocks] [--policy PATH]
        [--arena-radius 9.0 --arena-center X,Y | --no-boundary] --out OUT.npz [--rrd OUT.rrd]
        [--fusion kalman|ideal] [--predictor cv|lstm] [--threads 1] [--strict] [--quiet]

Several logs are one per drone, in drone-id order (the sorted pursuer and evader ids) or as ``ID=PATH``;
the topic profile (:mod:`psto_mj.sim2real.profiles`) says where each drone's streams are and which
conventions they follow. Without ``--evader`` the replay runs with the teammates only.

Per policy-rate frame (:mod:`psto_mj.sim2real.frames` says how the logs are aligned):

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
would fly; at the limit for a policy whose file says full speed), ``valid`` (T, P), ``evader_observed``
(T, P), ``cloud_age`` / ``odom_age`` (T, P), ``pursuers``,
``evader`` (-1 for none), ``info`` (JSON: the settings, each pursuer's extrinsic and twist frame, and the
summary below), and the out-of-distribution flags ``ood`` (T, P), ``saturated`` (T, P) and
``near_uniform`` (T, P) (:mod:`psto_mj.sim2real.ood`). Rows of pursuers that cannot be replayed, or
whose own data is stale at a frame, are NaN and not valid; a valid row is always finite.

The replay runs batch-1 inference on ``threads`` torch threads (default 1: on a 2-pursuer batch more
threads only add synchronisation) and ends with a summary: per pursuer, frames whose PSTO lies outside
the training distribution and frames where the action distribution is saturated or near-uniform.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from psto_mj.cli import flag_error
from psto_mj.comms import LinkConfig, SharedStateEstimator, TrackerConfig
from psto_mj.geometry import quat_to_mat
from psto_mj.perception.boundary import cast_boundary
from psto_mj.perception.pipeline import IntentEncoder, intent_vector, proprio_vector
from psto_mj.sim2real.frames import Frame, FrameConfig, FrameStream
from psto_mj.sim2real.logio import FlightLog, LogFormatError, LogWarning
from psto_mj.sim2real.ood import BetaProbe, action_flags, summarize
from psto_mj.sim2real.profiles import PROFILES, Team, TopicProfile, get_profile, parse_log_args, resolve_team
from psto_mj.tasks.config import ArenaConfig, TaskConfig
from psto_mj.tasks.lidar import LidarConfig, grid_pattern
from psto_mj.tasks.perception import INTENT_SLOTS
from psto_mj.validation import check_positive, check_vector

__all__ = [
    "Boundary",
    "OutOfDistributionWarning",
    "ReplayResult",
    "boundary_points",
    "load_policy",
    "main",
    "replay_log",
]


class OutOfDistributionWarning(LogWarning):
    """Many replayed frames lie outside what the policy saw in training, or its actions saturate."""


OOD_WARN_FRACTION = 0.2
"""Warn when this fraction of a pursuer's valid frames is out of distribution or has a degenerate action."""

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
    """A :class:`~psto_mj.policies.learned.LearnedPolicy` on ONNX Runtime (a replay is inference
    only): ``path``, else the shipped policy, else (until one ships) an untrained actor from seed 0,
    which warns (``psto`` names the shipped one too). ``PATH+sym`` is that policy averaged with its
    left-right reflection (as the shipped one is), ``PATH+plain`` (``psto+plain``) its network
    alone."""
    from psto_mj.policies import LEARNED_NAME, REFLECTION_SUFFIXES, last_suffix
    from psto_mj.policies.learned import LearnedPolicy, shipped_policy_path

    base, suffix = last_suffix(str(path), REFLECTION_SUFFIXES) if path else ("", "")
    if suffix:
        policy = load_policy(base)
        policy.symmetric = REFLECTION_SUFFIXES[suffix]
        return policy
    if path is not None and str(path).lower() != LEARNED_NAME:
        return LearnedPolicy(path, runtime="onnx")
    if shipped_policy_path().is_file():
        return LearnedPolicy(runtime="onnx")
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
    evader: int | None
    ood: np.ndarray | None = None
    saturated: np.ndarray | None = None
    near_uniform: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    summary_lines: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def save(self, path: str | Path) -> Path:
        """Write the npz (atomically, so a crash never leaves half a file)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: v for k, v in asdict(self).items() if isinstance(v, np.ndarray)}
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(
            tmp, **arrays, pursuers=np.array(self.pursuers),
            evader=np.array(-1 if self.evader is None else self.evader), info=np.array(json.dumps(self.info)),
        )  # fmt: skip
        tmp.replace(path)
        return path


def replay_log(
    log: str | Path | FlightLog | Team | Sequence[str | Path | FlightLog] | Mapping[int, str | Path],
    pursuers: Sequence[int],
    evader: int | None = None,
    policy: Any = None,
    *,
    boundary: Boundary | None = Boundary(),  # noqa: B008 -- frozen, so a shared default is safe
    fusion: str = "kalman",
    predictor: str | None = None,
    topics: str | Path | TopicProfile = "swarm-lio2-sim",
    twist_frame: str = "auto",
    lidar_offset: Sequence[float] | None = None,
    extrinsics_from_tf: bool = False,
    align_clocks: bool = False,
    rate_hz: float | None = None,
    evader_range: float = LidarConfig.r_max,
    tracker: TrackerConfig | None = None,
    rrd: str | Path | None = None,
    progress: bool = False,
    strict: bool = False,
    threads: int | None = 1,
    encode_threads: int | None = None,
) -> ReplayResult:
    """Replay ``log`` for the team ``pursuers`` against ``evader`` (see the module docstring).

    ``log``: one log (path or opened), several (one per drone, in drone-id order), a mapping
    ``{drone id: log}``, or a resolved :class:`~psto_mj.sim2real.profiles.Team`. ``evader`` None replays
    without one. ``topics``: a profile name, a YAML file or a :class:`TopicProfile`; ``twist_frame``,
    ``lidar_offset`` (3 or 6 numbers; None: the profile's default), ``extrinsics_from_tf`` and
    ``align_clocks`` as the CLI flags (:func:`~psto_mj.sim2real.profiles.resolve_team`).
    ``policy``: a LearnedPolicy (or anything with ``act_arrays``, ``flown``, ``psto`` and ``max_speed``), a
    policy file, or None for :func:`load_policy`'s default. ``predictor``: ``cv`` or ``lstm``; None takes the
    one the policy was trained with when its checkpoint says, else the simulator's default
    (``TaskConfig.predictor``).
    ``rate_hz`` defaults to the policy's rate, 1 / ``policy.psto.step_dt`` (its predictions are in policy
    steps). ``boundary=None`` injects no wall. ``threads``: torch threads during the replay (None: leave
    torch's setting); ``encode_threads``: pursuers whose PSTO is encoded at once (None: as many as
    there are cores; the result is the same). Raises LogFormatError for unusable logs, ValueError for
    bad arguments.
    """
    if fusion not in FUSIONS:
        raise ValueError(f"fusion must be one of {FUSIONS}, got {fusion!r}")
    profile = topics if isinstance(topics, TopicProfile) else get_profile(topics)
    if isinstance(log, Team):
        team = log
    else:
        logs = [log] if isinstance(log, (str, Path, FlightLog)) else log
        team = resolve_team(
            logs, pursuers, evader, profile, twist_frame=twist_frame, lidar_offset=lidar_offset,
            extrinsics_from_tf=extrinsics_from_tf, align_clocks=align_clocks, strict=strict,
        )  # fmt: skip
    if policy is None or isinstance(policy, (str, Path)):
        policy = load_policy(policy)
    privileged = "critic" in getattr(policy, "obs_groups", ())
    if privileged:
        raise ValueError(
            f"a {policy.kind} policy reads the simulator's privileged global_state, which a flight log "
            "does not have; replay a policy that acts on what the drones sense (psto, separated)"
        )
    trained_with = (getattr(policy, "meta", {}).get("task") or {}).get("predictor")
    predictor = predictor or trained_with or TaskConfig.predictor
    psto_cfg = policy.psto
    rate_hz = 1.0 / psto_cfg.step_dt if rate_hz is None else float(rate_hz)
    if abs(rate_hz * psto_cfg.step_dt - 1.0) > 1e-9:
        raise ValueError(f"rate_hz={rate_hz} does not match the policy's step_dt={psto_cfg.step_dt} s")
    cfg = FrameConfig(rate_hz, evader_range=evader_range)
    frames = FrameStream(team, pursuers, evader, cfg, strict=strict)
    n, total = len(frames.pursuers), len(frames)
    if encode_threads is None:
        encode_threads = min(n, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)
    encoder = IntentEncoder(n, psto_cfg, predictor, threads=max(1, int(encode_threads)))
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
        saturated=np.zeros(shape, bool),
        near_uniform=np.zeros(shape, bool),
    )
    out.info = {
        "logs": [str(lg.path) for lg in team.logs],
        "log": str(team.logs[0].path) if len(team.logs) == 1 else None,
        "profile": profile.name,
        "policy": str(getattr(policy, "path", None) or "untrained actor, seed 0"),
        "fusion": fusion,
        "predictor": predictor,
        "boundary": asdict(boundary) if boundary else None,
        "lidar_offset": list(frames.extrinsics[0].translation),
        "extrinsics": {str(d): e.as_dict() for d, e in zip(frames.pursuers, frames.extrinsics)},
        "cloud_frames": dict(zip(map(str, frames.pursuers), frames.cloud_frames)),
        "twist_frames": {str(d): s.twist_frame for d, s in team.sources.items()},
        "rate_hz": rate_hz,
        "replayed": frames.replayed.tolist(),
        **team.notes,
    }
    viz = None
    if rrd is not None:
        from psto_mj.viz.recording import ReplayRerun

        viz = ReplayRerun(rrd, frames.pursuers, frames.evader, psto_cfg, arena)
    import torch
    from tqdm import tqdm

    torch_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(int(threads))  # batch-1 inference: more threads only synchronise
    probe = BetaProbe(policy)
    prev = np.zeros((n, 2))
    non_finite = 0
    try:
        for frame in tqdm(frames, total=total, desc="replay", unit="frame", disable=not progress):
            row = _step(frame, shift, arena, directions, estimator, encoder, policy, prev, n)
            psto, proprio, action, command, ok, evader_world, clouds, bad = row
            beta = probe.params()
            k = frame.index
            out.psto[k, ok], out.proprio[k, ok] = psto[ok], proprio[ok]
            out.action[k, ok], out.command[k, ok] = action[ok], command[ok]
            out.valid[k], out.evader_observed[k] = ok, frame.evader_observed
            out.cloud_age[k], out.odom_age[k] = frame.cloud_age, frame.odom_age
            sat, uni = action_flags(action, float(policy.max_speed), *(beta or (None, None)))
            out.saturated[k], out.near_uniform[k] = sat & ok, uni & ok
            non_finite += int(bad.sum())
            prev = np.where(ok[:, None], command, 0.0)
            if viz is not None:
                viz.log_frame(frame, shift, clouds, psto, action, ok, evader_world)
    finally:
        probe.close()
        torch.set_num_threads(torch_threads)
        if viz is not None:
            viz.close()
    if non_finite:
        warnings.warn(
            LogWarning(f"{non_finite} pursuer-frame(s) gave a non-finite PSTO or action; marked invalid"),
            stacklevel=2,
        )
    _summarize(out, psto_cfg.r_max, probe.available)
    return out


def _summarize(out: ReplayResult, r_max: float, beta_known: bool) -> None:
    """Fill the out-of-distribution flags and summary, and warn for pursuers mostly off-distribution."""
    summary, lines = summarize(
        out.psto, out.valid, out.saturated, out.near_uniform, r_max, out.pursuers, beta_known
    )  # type: ignore[arg-type]
    out.ood = summary.pop("ood")
    out.info["summary"] = summary
    out.summary_lines = lines
    for d, entry in summary["pursuers"].items():
        if not entry["valid"]:
            continue
        shares = {
            "PSTO outside the training distribution": entry["ood_frames"] / entry["valid"],
            "action distribution saturated": entry["saturated_frames"] / entry["valid"],
            "action distribution near-uniform": entry["near_uniform_frames"] / entry["valid"],
        }
        if bad := [f"{what} in {100 * x:.0f} %" for what, x in shares.items() if x >= OOD_WARN_FRACTION]:
            warnings.warn(
                OutOfDistributionWarning(
                    f"pursuer {d}: {', '.join(bad)} of its valid frames: the policy is out of its depth "
                    f"here; its actions are not what it would do in a scene like its training"
                ),
                stacklevel=3,
            )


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
    if "intent" in getattr(policy, "obs_groups", ()):  # the Separated-Input ablation
        intent = intent_vector(*encoder.trajectories_body, encoder.cfg.r_max, INTENT_SLOTS)
        action = np.asarray(policy.act_arrays(psto, proprio, intent=intent), np.float64)
    else:
        action = np.asarray(policy.act_arrays(psto, proprio), np.float64)
    command = policy.flown(action, float(policy.max_speed))  # what the drones would fly
    ok = frame.replayed & frame.known & frame.fresh
    # Never a non-finite number in a valid row, whatever reached the encoder or the policy.
    finite = np.isfinite(action).all(axis=1) & np.isfinite(proprio).all(axis=1)
    finite &= np.isfinite(psto).all(axis=(1, 2, 3))
    return psto, proprio, action, command, ok & finite, evader_world, clouds, ok & ~finite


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


def _floats(*counts: int):
    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(x) for x in text.split(","))
        except ValueError:
            vals = ()
        if len(vals) not in counts or not np.isfinite(vals).all():
            want = " or ".join(map(str, counts))
            raise argparse.ArgumentTypeError(f"expected {want} comma-separated numbers, got {text!r}")
        return vals

    return parse


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m psto_mj.sim2real.replay",
        description="Replay flight logs through the simulator's PSTO encoder and policy.",
    )
    p.add_argument(
        "logs", nargs="*", metavar="LOG",
        help="rosbag2 folder, .mcap file or ROS 1 .bag; several: one per drone, in drone-id order or as "
        "ID=PATH (a --topics YAML may give them instead)",
    )  # fmt: skip
    p.add_argument("--pursuers", type=_ids, required=True, help="pursuer drone ids, e.g. 0,1")
    p.add_argument("--evader", type=int, default=None, help="evader drone id (default: none, teammates only)")
    p.add_argument(
        "--topics", default="swarm-lio2-sim",
        help=f"topic profile: {', '.join(PROFILES)} (default: swarm-lio2-sim) or a YAML file",
    )  # fmt: skip
    p.add_argument(
        "--twist-frame", choices=("auto", "world", "body"), default="auto",
        help="frame of the odometry twist (default auto: the profile's)",
    )  # fmt: skip
    p.add_argument(
        "--policy", default=None,
        help="policy .pt/.onnx (default and psto: the shipped policy, averaged with its left-right "
        "reflection); PATH+sym: a policy so averaged; PATH+plain or psto+plain: its network alone",
    )  # fmt: skip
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
        "--lidar-offset", type=_floats(3, 6), default=None,
        help="LiDAR pose in the odometry body frame, X,Y,Z m [,ROLL,PITCH,YAW deg] (default: 0,0,0.09 for "
        "swarm-lio2-sim, else zero with a warning)",
    )  # fmt: skip
    p.add_argument(
        "--extrinsics-from-tf", action="store_true", help="read the LiDAR extrinsic from the logs' /tf_static"
    )
    p.add_argument(
        "--align-clocks", action="store_true",
        help="shift disagreeing clocks: each log's first odometry stamp to the lowest drone id's, and "
        "receive times onto the header stamps",
    )  # fmt: skip
    p.add_argument("--threads", type=int, default=1, help="torch threads for inference (default: 1)")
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
    if args.evader is not None and args.evader in args.pursuers:
        parser.error(f"--evader {args.evader} is also listed in --pursuers")
    if args.lidar_offset is not None and args.extrinsics_from_tf:
        parser.error("--lidar-offset and --extrinsics-from-tf exclude each other")
    if args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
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
        profile = get_profile(args.topics)
        plain, by_id = parse_log_args(args.logs)
        if not args.logs and not any(e.log for e in profile.drones.values()):
            parser.error(f"give the LOG(s) (the {profile.describe()} names none)")
        result = replay_log(
            by_id or plain, args.pursuers, args.evader, args.policy, boundary=boundary, fusion=args.fusion,
            predictor=args.predictor, topics=profile, twist_frame=args.twist_frame,
            lidar_offset=args.lidar_offset, extrinsics_from_tf=args.extrinsics_from_tf,
            align_clocks=args.align_clocks, rrd=args.rrd, progress=not args.quiet and sys.stderr.isatty(),
            strict=args.strict, threads=args.threads,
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
    evader = (
        f"evader observed in {int(result.evader_observed.any(axis=1).sum())} frames"
        if result.evader is not None
        else "no evader"
    )
    print(
        f"{args.out}: {len(result)} frames ({span}), pursuers "
        f"{','.join(str(p) for p, v in zip(result.pursuers, ok) if v)} replayed, {evader}"
        + (f", {args.rrd}" if args.rrd else "")
    )
    print("\n".join(result.summary_lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
