"""A top-down figure of one pursuit episode: the arena, the obstacles, every drone's path and
where the episode ended (``python -m psto_mj.render --out episode.png``).

Quicker to read than a video when the question is *where* a chase went: which side of an
obstacle each pursuer took, where the evader slid along the wall, how close the team came.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from psto_mj.palette import EVADER_RGBA, PURSUER_RGBA

__all__ = ["FIGURE_SUFFIXES", "EpisodeTrack", "plot_track", "record_track"]

FIGURE_SUFFIXES = (".png", ".svg", ".pdf")
"""Output suffixes :func:`plot_track` writes (matplotlib's formats for a paper or a page)."""


@dataclass(frozen=True)
class EpisodeTrack:
    """What a figure of an episode needs, recorded once per control step."""

    positions: np.ndarray
    """(T + 1, n + 1, 2) planar positions, m: the pursuers, then the evader; row 0 is the reset."""
    obstacles: np.ndarray
    """(M, 2) centres of the square obstacles, m."""
    obstacle_size: float
    arena_radius: float
    capture_radius: float
    control_dt: float
    outcome: str
    seed: int | None

    @property
    def num_pursuers(self) -> int:
        return self.positions.shape[1] - 1

    @property
    def closest(self) -> np.ndarray:
        """(T + 1,) distance from the evader to the nearest pursuer at each step, m."""
        gaps = self.positions[:, :-1] - self.positions[:, -1:]
        return np.linalg.norm(gaps, axis=-1).min(axis=1)


def record_track(env: Any, controller: Any, seed: int | None = None) -> EpisodeTrack:
    """Fly one episode of ``controller`` in ``env`` and keep every drone's position."""
    from psto_mj.policies.rollout import run_episode

    rows: list[np.ndarray] = []
    run_episode(
        env, controller, seed=seed, callback=lambda e, ts, a: rows.append(e.task.state.pos[:, :2].copy())
    )
    task, cfg = env.task, env.task.config
    return EpisodeTrack(
        positions=np.stack(rows),
        obstacles=np.asarray(task.obstacles, dtype=float).reshape(-1, 2).copy(),
        obstacle_size=cfg.arena.obstacle_size,
        arena_radius=cfg.arena.radius,
        capture_radius=cfg.capture_radius,
        control_dt=cfg.control_dt,
        outcome=task.outcome,
        seed=seed,
    )


def plot_track(track: EpisodeTrack, out: str | Path, title: str | None = None) -> Path:
    """Write ``track`` as a top-down figure (``.png``, ``.svg`` or ``.pdf``): each path fades in from
    its start (a hollow marker) to its end (a filled one), and the capture ring is drawn where the
    evader was at the last step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Rectangle

    out = Path(out)
    if out.suffix.lower() not in FIGURE_SUFFIXES:
        raise ValueError(f"a trajectory figure is {', '.join(FIGURE_SUFFIXES)}; got {out.name}")
    n, steps = track.num_pursuers, len(track.positions) - 1
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    ax.add_patch(Circle((0, 0), track.arena_radius, fill=False, lw=2.0, color="0.25"))
    half = track.obstacle_size / 2
    for cx, cy in track.obstacles:
        ax.add_patch(Rectangle((cx - half, cy - half), 2 * half, 2 * half, color="0.55"))
    fade = np.linspace(0.25, 1.0, max(steps, 1))
    colors = [PURSUER_RGBA[i % len(PURSUER_RGBA)] for i in range(n)] + [EVADER_RGBA]
    labels = [f"pursuer {i}" for i in range(n)] + ["evader"]
    for k, (rgba, label) in enumerate(zip(colors, labels)):
        path = track.positions[:, k]
        segments = np.stack([path[:-1], path[1:]], axis=1)
        shades = np.tile(np.asarray(rgba[:3]), (len(segments), 1))
        lines = LineCollection(segments, colors=np.column_stack([shades, fade[: len(segments)]]), lw=2.0)
        ax.add_collection(lines)
        ax.plot(*path[0], "o", mfc="none", mec=rgba, ms=8)
        ax.plot(*path[-1], "o", color=rgba, ms=8, label=label)
    end = track.positions[-1, -1]
    ax.add_patch(Circle(end, track.capture_radius, fill=False, ls="--", color=EVADER_RGBA))
    r = track.arena_radius * 1.05
    ax.set(xlim=(-r, r), ylim=(-r, r), aspect="equal", xlabel="x (m)", ylabel="y (m)")
    seconds = steps * track.control_dt
    summary = f"{track.outcome} after {steps} steps ({seconds:.1f} s); closest {track.closest.min():.2f} m"
    ax.set_title(f"{title}\n{summary}" if title else summary, fontsize=10)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
