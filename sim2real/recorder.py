"""Record simulated episodes as flight logs in the replay's schema (docs/log_schema.md).

    python -m psto_mj.sim2real.recorder --controller NAME --pursuers 2 --obstacles 3 \\
        --evader-speed 1.2 --seed 0 --out LOG [--steps N] [--lossy-link] [--no-lidar-noise] \\
        [--sim-out SIM.npz] [--rrd SIM.rrd] [--overwrite]

Drone ids: pursuers 0..N-1, the evader N. At every policy step k (stamp ``start_time + k * control_dt``,
receive time = stamp) the recorder writes what the drones' software would publish:

* ``/quad{i}/lidar_slam/odom`` of every pursuer: true pose, world-frame velocity, body rates;
* ``/quad{i}/cloud_registered_body`` of every pursuer: the simulated LiDAR cloud as the driver publishes
  it, in the body frame (sensor-frame points + LIDAR_OFFSET), float32 x y z plus ``intensity``
  (float32), ``tag`` and ``line`` (uint8) so that replay exercises the decoder's layout handling;
* ``/quad{N}/lidar_slam/odom`` of the evader only at steps where some pursuer observes it (range and
  line of sight): the evader topic carries the state that was shared, which is the replay's
  observation rule (:mod:`psto_mj.sim2real.frames`).

Exact round trip: record with the ideal link (the default here) and domain randomisation off (the task
default), replay with ``--fusion ideal``; the LiDAR noise may stay on (the cloud is recorded as is).
Replaying then gives back the simulation's own PSTO tensors (to float32 rounding of the offset) and
actions. The recorded cloud already holds the simulated wall and floor: replay with ``--no-boundary``,
or with the boundary when LiDAR noise is off (the injected wall then coincides with the simulated one).

With ``--lossy-link`` the simulation's teammates and evader were seen through per-receiver delays and
losses that a log, with one receive time per message, cannot carry; the recorder writes the states as
sent (receive time = stamp). The replay then reproduces the LiDAR channel, the proprioception and the
teammate/evader states as sent, but not the simulation's delayed estimates, so the intent channel and
the actions differ. Randomisation noise on shared states and proprioception is not in the log either.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from psto_mj.cli import controller_config, controller_from_args, episode_parser, fail
from psto_mj.policies.rollout import EpisodeResult, run_episode
from psto_mj.sim2real.logio import LogWriter
from psto_mj.tasks.lidar import LIDAR_OFFSET

__all__ = ["Recording", "cloud_fields", "main", "record_episode"]


@dataclass
class Recording:
    """The episode a log was recorded from and what the simulation itself computed, per policy step."""

    result: EpisodeResult
    t: np.ndarray  # (T+1,) stamps written, s
    psto: np.ndarray  # (T+1, N, 2, rows, cols): observation k (action k was computed from it)
    proprio: np.ndarray  # (T+1, N, 12)
    action: np.ndarray  # (T, N, 2): the controller's output at step k
    evader_observed: np.ndarray  # (T+1, N)

    def save(self, path: str | Path) -> Path:
        """The simulation's own tensors as an npz (keys as the replay's output)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path, t=self.t, psto=self.psto, proprio=self.proprio, action=self.action,
            evader_observed=self.evader_observed, outcome=np.array(self.result.outcome),
        )  # fmt: skip
        return path


def cloud_fields(points_sensor: np.ndarray, elev_min_deg: float = -10.0, d_elev_deg: float = 5.0) -> dict:
    """Driver-like extra fields: intensity falling with range, tag 0, line = elevation band."""
    p = np.asarray(points_sensor, np.float64)
    r = np.linalg.norm(p, axis=1)
    elev = np.degrees(np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1])))
    return {
        "intensity": (100.0 * np.exp(-r / 10.0)).astype(np.float32),
        "tag": np.zeros(len(p), np.uint8),
        "line": np.clip((elev - elev_min_deg) // d_elev_deg, 0, 255).astype(np.uint8),
    }


def record_episode(
    env: Any,
    controller: Any,
    out: str | Path,
    seed: int | None = None,
    *,
    start_time: float = 0.0,
    chunk_size: int = 1 << 18,
    overwrite: bool = False,
    callback: Callable[..., None] | None = None,
) -> Recording:
    """Run one episode of ``env`` with ``controller`` and write it to the rosbag2 folder ``out``.

    ``callback(env, timestep, action)`` runs after each step is written (e.g. a rerun recorder).
    Warns when the link or the randomisation makes an exact round trip impossible (module docstring).
    """
    task = env.task
    cfg = task.config
    if cfg.link.enabled:
        warnings.warn(
            "recording with a lossy link: the log carries states as sent, so replaying it will not "
            "reproduce the simulation's delayed estimates (see psto_mj.sim2real.recorder)",
            stacklevel=2,
        )
    if cfg.randomization.enabled:
        warnings.warn(
            "randomisation noise on shared states and proprioception is not in the log", stacklevel=2
        )
    n, dt = cfg.num_pursuers, cfg.control_dt
    offset32 = LIDAR_OFFSET.astype(np.float32)
    steps: dict[str, list] = {"t": [], "psto": [], "proprio": [], "action": [], "evader_observed": []}
    writer = LogWriter(out, chunk_size=chunk_size, overwrite=overwrite)

    def on_step(env_: Any, ts: Any, action: np.ndarray | None) -> None:
        task_ = env_.task
        t = start_time + task_.step_count * dt
        state, perception = task_.state, task_.perception
        for i in range(n):
            writer.write_odometry(i, t, state.pos[i], state.quat[i], state.vel[i], state.omega[i])
            cloud = perception.clouds[i]
            # As the driver publishes it: body frame, float32 (the offset is added in float32).
            writer.write_cloud(i, t, cloud + offset32, extra_fields=cloud_fields(cloud))
        observed = np.asarray(perception.evader_observed, bool)
        if observed.any():
            writer.write_odometry(n, t, state.pos[n], state.quat[n], state.vel[n], state.omega[n])
        steps["t"].append(t)
        steps["psto"].append(np.array(ts.observation["psto"], np.float32))
        steps["proprio"].append(np.array(ts.observation["proprio"], np.float32))
        steps["evader_observed"].append(observed.copy())
        if action is not None:
            steps["action"].append(np.asarray(action, np.float64).copy())
        if callback is not None:
            callback(env_, ts, action)

    with writer:
        result = run_episode(env, controller, seed=seed, callback=on_step)
    if not any(o.any() for o in steps["evader_observed"]):
        warnings.warn(
            f"{out}: the evader was never observed, so the log has no evader topic (replay without --evader)",
            stacklevel=2,
        )
    return Recording(
        result,
        np.array(steps["t"]),
        np.stack(steps["psto"]),
        np.stack(steps["proprio"]),
        np.stack(steps["action"]) if steps["action"] else np.zeros((0, n, 2)),
        np.stack(steps["evader_observed"]),
    )


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; bad flags exit 2 with one line."""
    parser = episode_parser(
        "python -m psto_mj.sim2real.recorder",
        "Run a simulated episode and record it as a rosbag2/MCAP flight log.",
    )
    parser.add_argument("--out", required=True, help="output rosbag2 folder")
    parser.add_argument("--steps", type=int, default=None, help="episode length in policy steps (300)")
    parser.add_argument("--lossy-link", action="store_true", help="simulate the lossy link (no exact replay)")
    parser.add_argument("--no-lidar-noise", action="store_true", help="exact LiDAR ranges")
    parser.add_argument("--start-time", type=float, default=0.0, help="stamp of step 0, s (default: 0)")
    parser.add_argument("--sim-out", default=None, help="also save the simulation's own PSTO/actions (.npz)")
    parser.add_argument("--rrd", default=None, help="also write a rerun recording of the episode")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing log")
    args = parser.parse_args(argv)

    from psto_mj.tasks import make_env

    overrides: dict[str, Any] = {"link.enabled": args.lossy_link}
    if args.no_lidar_noise:
        overrides["lidar.noise"] = False
    if args.steps is not None:
        overrides["episode_steps"] = args.steps
    if not 0.0 <= args.start_time < 2**31:
        fail(parser, f"--start-time must be in [0, 2^31) s, got {args.start_time}")
    controller = controller_from_args(parser, args)
    config = controller_config(parser, args, controller, **overrides)
    env = make_env(config=config, seed=args.seed)
    viz = None
    if args.rrd:
        from psto_mj.viz.recording import EpisodeRerun

        viz = EpisodeRerun(args.rrd, env.task)
    try:
        rec = record_episode(
            env, controller, args.out, seed=args.seed, start_time=args.start_time, overwrite=args.overwrite,
            callback=None if viz is None else lambda e, ts, a: viz.log_step(e.task, ts, a),
        )  # fmt: skip
    except (FileExistsError, OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    finally:
        if viz is not None:
            viz.close()
    if args.sim_out:
        rec.save(args.sim_out)
    n = config.num_pursuers
    seen = int(rec.evader_observed.any(axis=1).sum())
    replay = [f"python -m psto_mj.sim2real.replay {args.out}", f"--pursuers {','.join(map(str, range(n)))}"]
    replay += [f"--evader {n}"] if seen else []  # never observed: no evader topic, replay without one
    replay += [f"--fusion {'kalman' if args.lossy_link else 'ideal'}", "--no-boundary"]
    replay += [f"--predictor {config.predictor}"]
    if getattr(controller, "path", None) is not None:  # a policy file: the same policy replays exactly
        replay += [f"--policy {controller.path}"]
    print(
        f"{args.out}: {len(rec.t)} steps ({rec.t[-1] - rec.t[0]:.1f} s), outcome {rec.result.outcome}; "
        f"pursuers 0..{n - 1}, evader {n} (observed in {seen} steps)"
    )
    print(f"replay: {' '.join(replay)} --out OUT.npz")
    return 0


if __name__ == "__main__":
    sys.exit(main())
