"""rerun recordings (offline ``.rrd`` files, no viewer needed) of simulated episodes and log replays.

Both writers lay a recording out the same way, on the timelines ``step`` (policy step / replay frame)
and ``time`` (seconds since the start):

* ``world/arena`` (static wall circle), ``world/obstacles`` (simulation only);
* ``world/pursuer_{i}`` and ``world/evader`` positions, ``world/trace/...`` trajectories (last
  :data:`TRACE_POINTS`), ``world/pursuer_{i}/cloud`` each pursuer's point cloud in the world frame
  (thinned to :data:`CLOUD_POINTS`),
  ``world/evader_prediction`` the evader trajectory pursuer 0 encodes;
* ``psto/pursuer_{i}/lidar`` and ``psto/pursuer_{i}/intent``: the two PSTO channels as images, higher
  elevation up (LiDAR: brighter = closer; intent: red = evader attraction, blue = teammate repulsion);
* ``action/pursuer_{i}/vx|vy`` (m/s), ``reward/...`` and ``events`` (outcome) in simulation,
  ``observed/pursuer_{i}`` in a replay.

:class:`EpisodeRerun` is what ``python -m psto_mj.render --rrd`` uses; :class:`ReplayRerun` is
``python -m psto_mj.sim2real.replay --rrd``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from psto_mj.geometry import quat_to_mat
from psto_mj.palette import EVADER_RGBA, PURSUER_RGBA, rgb8
from psto_mj.perception.psto import PSTOConfig

__all__ = ["EpisodeRerun", "ReplayRerun", "intent_image", "lidar_image"]

PURSUER_RGB = tuple(rgb8(c) for c in PURSUER_RGBA)
EVADER_RGB = rgb8(EVADER_RGBA)
INTENT_SCALE = 1.0  # |intent| mapped to full colour; evader values are V_e / distance, ~0.2..2
TRACE_POINTS = 200
"""Trajectories show the last 200 positions (20 s): re-logging whole traces grows quadratically."""
CLOUD_POINTS = 5000
"""Clouds are thinned to at most this many points per frame (every k-th point), to bound file size."""


def lidar_image(channel: np.ndarray, r_max: float) -> np.ndarray:
    """(rows, cols) LiDAR channel -> uint8 grey image, highest elevation in the top row."""
    return (np.clip(np.nan_to_num(channel[::-1]) / r_max, 0.0, 1.0) * 255).astype(np.uint8)


def intent_image(channel: np.ndarray) -> np.ndarray:
    """(rows, cols) intent channel -> uint8 RGB: red > 0 (evader), blue < 0 (teammates), black 0."""
    v = np.clip(np.nan_to_num(channel[::-1]) / INTENT_SCALE, -1.0, 1.0)
    img = np.zeros((*v.shape, 3), np.uint8)
    img[..., 0] = (np.maximum(v, 0) * 255).astype(np.uint8)
    img[..., 2] = (np.maximum(-v, 0) * 255).astype(np.uint8)
    img[..., 1] = (np.abs(v) * 60).astype(np.uint8)
    return img


class _Rerun:
    """One offline recording stream; the shared layout of both writers."""

    def __init__(self, path: str | Path, app_id: str, num_pursuers: int, psto: PSTOConfig) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.n, self.psto = num_pursuers, psto
        self.rec = rr.RecordingStream(app_id)
        self.rec.set_sinks(rr.FileSink(str(self.path)))
        self.rec.set_log_time_enabled(False)  # wall-clock time would make two recordings differ
        self.traces: list[list[np.ndarray]] = [[] for _ in range(num_pursuers + 1)]
        self._closed = False

    def _name(self, i: int) -> str:
        return "evader" if i == self.n else f"pursuer_{i}"

    def _color(self, i: int) -> tuple[int, int, int]:
        return EVADER_RGB if i == self.n else PURSUER_RGB[i % len(PURSUER_RGB)]

    def arena(self, radius: float, segments: int = 128) -> None:
        a = np.linspace(0.0, 2 * np.pi, segments + 1)
        ring = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)], -1)
        self.rec.log("world/arena", rr.LineStrips3D([ring], colors=[(160, 160, 160)]), static=True)

    def time(self, step: int, seconds: float) -> None:
        self.rec.set_time("step", sequence=int(step))
        self.rec.set_time("time", duration=float(seconds))

    def drone(self, i: int, pos: np.ndarray) -> None:
        """Position and trajectory of drone i (evader: i = n)."""
        name, color = self._name(i), self._color(i)
        self.rec.log(f"world/{name}", rr.Points3D([pos], radii=0.15, colors=[color]))
        trace = self.traces[i]
        trace.append(np.asarray(pos, np.float64).copy())
        del trace[:-TRACE_POINTS]
        if len(trace) > 1:
            self.rec.log(f"world/trace/{name}", rr.LineStrips3D([np.array(trace)], colors=[color]))

    def cloud(self, i: int, points_sensor: np.ndarray, origin: np.ndarray, quat: np.ndarray) -> None:
        """Sensor-frame points of pursuer i, drawn in the world frame."""
        pts = np.asarray(points_sensor, np.float64)
        pts = pts[:: -(-len(pts) // CLOUD_POINTS)] if len(pts) > CLOUD_POINTS else pts
        world = pts @ quat_to_mat(quat).T + origin
        self.rec.log(f"world/{self._name(i)}/cloud", rr.Points3D(world, radii=0.03, colors=[self._color(i)]))

    def prediction(self, points: np.ndarray) -> None:
        pts = np.asarray(points)
        pts = pts[np.isfinite(pts).all(axis=1)]
        self.rec.log("world/evader_prediction", rr.Points3D(pts, radii=0.06, colors=[(255, 77, 153)]))

    def psto_images(self, i: int, psto: np.ndarray) -> None:
        self.rec.log(f"psto/{self._name(i)}/lidar", rr.Image(lidar_image(psto[0], self.psto.r_max)))
        self.rec.log(f"psto/{self._name(i)}/intent", rr.Image(intent_image(psto[1])))

    def action(self, i: int, action: np.ndarray) -> None:
        self.rec.log(f"action/{self._name(i)}/vx", rr.Scalars(float(action[0])))
        self.rec.log(f"action/{self._name(i)}/vy", rr.Scalars(float(action[1])))

    def close(self) -> None:
        """Flush everything to the file; idempotent."""
        if not self._closed:
            self._closed = True
            self.rec.flush()
            self.rec.disconnect()


class EpisodeRerun(_Rerun):
    """A rerun recording of one simulated episode: call :meth:`log_step` after reset and every step.

    Args:
        path: the ``.rrd`` file to write.
        task: the pursuit task (``env.task``), for the team size, arena and PSTO settings.
    """

    def __init__(self, path: str | Path, task: Any) -> None:
        cfg = task.config
        super().__init__(path, "psto_mj_episode", cfg.num_pursuers, cfg.psto)
        self.dt = cfg.control_dt
        self.arena(cfg.arena.radius)

    def log_step(self, task: Any, timestep: Any, action: np.ndarray | None) -> None:
        """Log the task's current state; ``action`` is the one that led here (None after a reset)."""
        from psto_mj.tasks.lidar import lidar_origins

        n, cfg = self.n, task.config
        self.time(task.step_count, task.step_count * self.dt)
        if action is None:  # a new episode: obstacles moved
            self.traces = [[] for _ in range(n + 1)]
            obs = np.asarray(task.obstacles, np.float64).reshape(-1, 2)
            h, s = cfg.arena.obstacle_height, cfg.arena.obstacle_size
            centers = np.hstack([obs, np.full((len(obs), 1), h / 2)])
            self.rec.log(
                "world/obstacles", rr.Boxes3D(centers=centers, half_sizes=[(s / 2, s / 2, h / 2)] * len(obs))
            )
        state, perception = task.state, task.perception
        for i in range(n + 1):
            self.drone(i, state.pos[i])
        origin = lidar_origins(state.pos[:n], quat_to_mat(state.quat[:n]))
        for i in range(n):
            self.cloud(i, perception.clouds[i], origin[i], state.quat[i])
            self.psto_images(i, perception.psto[i])
            if action is not None:
                self.action(i, np.asarray(action)[i])
        self.prediction(perception.evader_prediction[0])
        if action is not None and timestep.reward is not None:
            self.rec.log("reward/total", rr.Scalars(float(timestep.reward)))
            for term, value in task.reward_terms.items():
                self.rec.log(f"reward/{term}", rr.Scalars(float(value)))
        if timestep.last():
            self.rec.log("events", rr.TextLog(f"outcome: {task.outcome} after {task.step_count} steps"))


class ReplayRerun(_Rerun):
    """A rerun recording of a log replay: call :meth:`log_frame` once per frame.

    Args:
        path: the ``.rrd`` file to write.
        pursuers, evader: the drone ids (used in the recording's entity names as pursuer_{row}).
        psto: the encoder configuration.
        arena: the injected boundary (arena frame, centre at the origin), or None.
    """

    def __init__(
        self, path: str | Path, pursuers: Sequence[int], evader: int, psto: PSTOConfig, arena: Any = None
    ) -> None:
        super().__init__(path, "psto_mj_replay", len(pursuers), psto)
        self.ids = tuple(pursuers)
        if arena is not None:
            self.arena(arena.radius)
        self.rec.log(
            "events",
            rr.TextLog(f"replay: pursuers {list(self.ids)} (rows 0..), evader {evader}"),
            static=True,
        )

    def log_frame(
        self,
        frame: Any,
        shift: np.ndarray,
        clouds: Sequence[np.ndarray],
        psto: np.ndarray,
        action: np.ndarray,
        ok: np.ndarray,
        evader_world: np.ndarray,
    ) -> None:
        """Log one :class:`~psto_mj.sim2real.frames.Frame` with what the replay computed for it
        (``clouds``: the sensor-frame clouds encoded, wall included; positions shifted by ``-shift``)."""
        self.time(frame.index, frame.t)
        for i in np.flatnonzero(frame.known):
            self.drone(int(i), frame.pos[i] - shift)
        ev = frame.messages.pos[frame.messages.subject == self.n]
        if len(ev):
            self.drone(self.n, ev[-1] - shift)
        for i in np.flatnonzero(ok):
            self.cloud(int(i), clouds[i], frame.origin[i] - shift, frame.quat[i])
            self.psto_images(int(i), psto[i])
            self.action(int(i), action[i])
            self.rec.log(f"observed/{self._name(int(i))}", rr.Scalars(float(frame.evader_observed[i])))
        if ok.any():
            self.prediction(evader_world[int(np.flatnonzero(ok)[0])])
