"""Headless MP4, or a top-down trajectory figure, of one pursuit episode:
``python -m psto_mj.render --help``.

Works with no display: MuJoCo renders through OSMesa (``MUJOCO_GL=osmesa``, which importing
psto_mj selects when no display and no MUJOCO_GL is set) or EGL. Cameras: ``top`` (the whole
arena from above), ``chase`` (follows pursuer 0 and looks at the evader), ``both`` (side by
side). Overlays drawn into the scene: the capture-radius ring around the evader, every drone's
trajectory trace, and the evader prediction pursuer 0 uses. The machinery is
:mod:`psto_mj.viz.video`; ``--out`` ending in ``.png``, ``.svg`` or ``.pdf`` writes the whole
episode as one top-down figure instead (:mod:`psto_mj.viz.trajectory`, drawn with matplotlib).
"""

from __future__ import annotations

import sys
from pathlib import Path

from psto_mj.cli import env_from_args, episode_parser, fail
from psto_mj.viz.trajectory import FIGURE_SUFFIXES, plot_track, record_track
from psto_mj.viz.video import EpisodeRenderer, VideoWriter, render_episode

# The names this module offered before the machinery moved to psto_mj.viz.video.
__all__ = ["EpisodeRenderer", "VideoWriter", "main", "render_episode"]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m psto_mj.render``; bad flags exit 2 with one line."""
    parser = episode_parser(
        "python -m psto_mj.render", "Render one pursuit episode to an MP4, headless (OSMesa or EGL)."
    )
    parser.add_argument(
        "--out",
        default="episode.mp4",
        help="output path (default: episode.mp4): .mp4 for a video, "
        f"{'/'.join(FIGURE_SUFFIXES)} for a top-down figure of the whole episode",
    )
    parser.add_argument(
        "--camera", choices=("top", "chase", "both"), default="both", help="views (default: both)"
    )
    parser.add_argument("--width", type=int, default=640, help="width of one view in pixels (default: 640)")
    parser.add_argument("--height", type=int, default=480, help="height in pixels (default: 480)")
    parser.add_argument("--rrd", default=None, help="also write a rerun recording to this .rrd path")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if not (16 <= args.width <= 4096 and 16 <= args.height <= 4096):
        fail(parser, f"--width/--height must be in [16, 4096], got {args.width}x{args.height}")
    suffix = Path(args.out).suffix.lower()
    if suffix not in (".mp4", *FIGURE_SUFFIXES):
        fail(parser, f"--out must end in .mp4 or {', '.join(FIGURE_SUFFIXES)}, got {args.out!r}")
    if suffix in FIGURE_SUFFIXES and args.rrd:
        fail(parser, "--rrd records a video's episode; give --out a .mp4 path with it")
    env, controller = env_from_args(parser, args)
    if suffix in FIGURE_SUFFIXES:
        track = record_track(env, controller, seed=args.seed)
        cfg = env.task.config
        title = (
            f"{controller.name}: {cfg.num_pursuers} pursuers, {cfg.num_obstacles} obstacles, "
            f"evader {cfg.evader_speed:g} m/s, seed {args.seed}"
        )
        plot_track(track, args.out, title)
        print(f"{args.out}: {len(track.positions) - 1} steps, outcome {track.outcome}")
        return 0
    result = render_episode(
        env,
        controller,
        args.out,
        seed=args.seed,
        camera=args.camera,
        width=args.width,
        height=args.height,
        rrd=args.rrd,
        progress=not args.quiet,
    )
    print(
        f"{args.out}: {result.steps} steps, outcome {result.outcome}" + (f", {args.rrd}" if args.rrd else "")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
