"""Video of pursuit episodes: the scene's cameras and overlays, frames, and H.264 MP4 writing.

:class:`EpisodeRenderer` draws frames of a running environment through MuJoCo's offscreen
renderer (OSMesa or EGL, so no display is needed): cameras ``top`` (the whole arena from above),
``chase`` (follows pursuer 0 and looks at the evader) or ``both`` side by side, with the
capture-radius ring around the evader, every drone's trajectory trace and the evader prediction
pursuer 0 uses drawn into the scene. :class:`VideoWriter` encodes frames to MP4 and
:func:`render_episode` runs one episode into both. The command line is ``python -m psto_mj.render``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from psto_mj.palette import EVADER_RGBA, PURSUER_RGBA

if TYPE_CHECKING:  # the rollout pulls in dm_control: only when an episode runs
    from psto_mj.policies.rollout import EpisodeResult

TRACE_LEN = 600
"""Positions kept per drone trace (60 s at the policy rate)."""
RING_SEGMENTS = 48
"""Line segments of the capture-radius ring."""


class EpisodeRenderer:
    """Renders frames of a running pursuit environment.

    Args:
        env: the composer environment.
        camera: ``top``, ``chase`` or ``both``.
        width, height: size of one camera view in pixels.
    """

    def __init__(self, env: Any, camera: str = "both", width: int = 640, height: int = 480) -> None:
        if camera not in ("top", "chase", "both"):
            raise ValueError(f"camera must be top, chase or both, got {camera!r}")
        self.env, self.camera = env, camera
        self.width, self.height = width, height
        self.renderer: mujoco.Renderer | None = None
        self.model = None
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = (1, 1, 1, 0, 1, 0)  # wall (4) on, collision primitives (3) off
        self.top = mujoco.MjvCamera()
        self.top.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.chase = mujoco.MjvCamera()
        self.chase.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.chase.distance, self.chase.elevation = 5.5, -28.0
        self._azimuth: float | None = None
        self.traces: list[list[np.ndarray]] = []
        n = env.task.num_pursuers
        self.colors = [np.array(PURSUER_RGBA[i], dtype=np.float32) for i in range(n)]
        self.colors.append(np.array(EVADER_RGBA, dtype=np.float32))

    def reset(self) -> None:
        """Call after ``env.reset()``: composer may have recompiled the physics."""
        physics = self.env.physics
        if self.model is not physics.model.ptr:
            if self.renderer is not None:
                self.renderer.close()
            self.model, self.data = physics.model.ptr, physics.data.ptr
            self.renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
            self.top.fixedcamid = physics.bind(
                self.env.task.arena.mjcf_model.find("camera", "top")
            ).element_id
        self.traces = [[] for _ in self.colors]
        self._azimuth = None

    def frame(self) -> np.ndarray:
        """RGB frame (H, W or 2W, 3) uint8 of the current state."""
        state = self.env.task.state
        for trace, p in zip(self.traces, state.pos):
            trace.append(p.copy())
            del trace[:-TRACE_LEN]
        views = []
        if self.camera in ("top", "both"):
            views.append(self._render(self.top))
        if self.camera in ("chase", "both"):
            self._aim_chase(state)
            views.append(self._render(self.chase))
        return np.concatenate(views, axis=1)

    def _aim_chase(self, state: dict[str, np.ndarray]) -> None:
        n = self.env.task.num_pursuers
        p0, pe = state.pos[0], state.pos[n]
        self.chase.lookat[:] = 0.35 * p0 + 0.65 * pe
        target = np.degrees(np.arctan2(pe[1] - p0[1], pe[0] - p0[0]))
        if self._azimuth is None:
            self._azimuth = target
        # Follow the bearing smoothly: a camera that snaps with every jink is unwatchable.
        delta = (target - self._azimuth + 180.0) % 360.0 - 180.0
        self._azimuth += 0.15 * delta
        self.chase.azimuth = self._azimuth

    def _render(self, cam: mujoco.MjvCamera) -> np.ndarray:
        r = self.renderer
        r.update_scene(self.data, camera=cam, scene_option=self.option)
        self._decorate(r.scene)
        return r.render()

    def _decorate(self, scene: mujoco.MjvScene) -> None:
        task = self.env.task
        state = task.state
        n = task.num_pursuers
        z = 0.03
        ring = self._circle(state.pos[n], task.config.capture_radius, z)
        for a, b in zip(ring[:-1], ring[1:]):
            self._line(scene, a, b, (1.0, 0.6, 0.1, 0.9), 3.0)
        for trace, color in zip(self.traces, self.colors):
            pts = trace[::3] + trace[-1:]
            for a, b in zip(pts[:-1], pts[1:]):
                self._line(scene, a, b, color, 2.0)
        pred = task.perception.evader_prediction
        if np.isfinite(pred[0]).all():
            for p in pred[0]:
                self._sphere(scene, p, 0.07, (1.0, 0.3, 0.6, 0.8))

    @staticmethod
    def _circle(center: np.ndarray, radius: float, z: float) -> np.ndarray:
        a = np.linspace(0, 2 * np.pi, RING_SEGMENTS + 1)
        return np.stack(
            [center[0] + radius * np.cos(a), center[1] + radius * np.sin(a), np.full_like(a, z)], -1
        )

    @staticmethod
    def _line(scene: mujoco.MjvScene, a: Any, b: Any, rgba: Any, width: float) -> None:
        if scene.ngeom >= scene.maxgeom:
            return
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(
            g,
            mujoco.mjtGeom.mjGEOM_LINE,
            np.zeros(3),
            np.zeros(3),
            np.zeros(9),
            np.asarray(rgba, dtype=np.float32),
        )
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, np.asarray(a, float), np.asarray(b, float))
        scene.ngeom += 1

    @staticmethod
    def _sphere(scene: mujoco.MjvScene, p: Any, radius: float, rgba: Any) -> None:
        if scene.ngeom >= scene.maxgeom:
            return
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom],
            mujoco.mjtGeom.mjGEOM_SPHERE,
            np.array([radius, 0, 0]),
            np.asarray(p, float),
            np.eye(3).ravel(),
            np.asarray(rgba, dtype=np.float32),
        )
        scene.ngeom += 1

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


class VideoWriter:
    """H.264 MP4 through PyAV (bundled FFmpeg), yuv420p so every player opens it."""

    def __init__(self, path: str | Path, fps: int) -> None:
        import av

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._av = av
        self._container = av.open(str(self.path), mode="w")
        self._stream = None
        self.fps = fps
        self.frames = 0

    def write(self, frame: np.ndarray) -> None:
        h, w = frame.shape[:2]
        frame = frame[: h - h % 2, : w - w % 2]
        if self._stream is None:
            self._stream = self._container.add_stream("libx264", rate=self.fps)
            self._stream.width, self._stream.height = frame.shape[1], frame.shape[0]
            self._stream.pix_fmt = "yuv420p"
            self._stream.options = {"crf": "23", "preset": "veryfast"}
        vf = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        for packet in self._stream.encode(vf):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._stream is not None:
            for packet in self._stream.encode():
                self._container.mux(packet)
        self._container.close()


def render_episode(
    env: Any,
    controller: Any,
    out: str | Path,
    seed: int | None = None,
    camera: str = "both",
    width: int = 640,
    height: int = 480,
    rrd: str | Path | None = None,
    progress: bool = True,
) -> EpisodeResult:
    """Run one episode and write it as an MP4 (and optionally a rerun ``.rrd``); returns the result."""
    from tqdm import tqdm

    from psto_mj.policies.rollout import run_episode

    renderer = EpisodeRenderer(env, camera, width, height)
    fps = int(round(1.0 / env.task.config.control_dt))
    writer = VideoWriter(out, fps)
    recorder = None
    if rrd is not None:
        from psto_mj.viz.recording import EpisodeRerun

        recorder = EpisodeRerun(rrd, env.task)
    bar = tqdm(
        total=env.task.config.episode_steps, desc="render", unit="step", disable=not progress, mininterval=1.0
    )

    def on_step(env_: Any, ts: Any, action: np.ndarray | None) -> None:
        if action is None:
            renderer.reset()
        else:
            bar.update(1)
        writer.write(renderer.frame())
        if recorder is not None:
            recorder.log_step(env_.task, ts, action)

    try:
        result = run_episode(env, controller, seed=seed, callback=on_step)
    finally:
        bar.close()
        writer.close()
        renderer.close()
        if recorder is not None:
            recorder.close()
    return result
