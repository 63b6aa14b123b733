"""Evaluate pursuers over a grid of conditions: ``python -m psto_mj.evaluate --help``.

Writes to DIR: ``results.csv`` (a row per controller and condition, in fixed columns),
``report.md`` (tables in the layout of the paper's Tables I and II, the paper's figures as
labelled reference columns), ``success_rate.png`` and ``capture_time.png``, and
``episodes.jsonl`` + ``run.json``, from which ``--rebuild DIR`` rewrites the others.
``--merge DIR,DIR`` puts runs made apart on the same grid into one table (``--table paper-1``
checks that they hold all of Table I's controllers).

An episode's seed depends only on (speed, obstacles, team size, episode index, --seed), so
every controller meets the same initial layouts (a paired comparison) and results.csv is
the same byte for byte whatever --workers and --backend are (--backend ray: the episodes run
as Ray tasks on a cluster, --ray-address, or on a local Ray instance). A worker builds one
environment per condition and reseeds it per episode: compiling the MuJoCo model costs about
as much as an episode.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

from psto_mj.cli import add_override_flag, fail, flag_error, parse_assignments, parse_list
from psto_mj.evaluation.cluster import require_ray
from psto_mj.evaluation.grid import (
    Condition,
    ControllerSpec,
    EpisodeRecord,
    Metrics,
    episode_seed,
    run_grid,
    summarize,
)
from psto_mj.evaluation.merge import merge_runs
from psto_mj.evaluation.paper import TABLES, paper_column
from psto_mj.evaluation.parallel import BACKENDS, Backend
from psto_mj.evaluation.plots import write_plots
from psto_mj.evaluation.report import (
    CSV_COLUMNS,
    PROTOCOLS,
    read_run,
    run_metadata,
    write_csv,
    write_outputs,
    write_report,
    write_run,
    write_tables,
)

# The names this module offered before the grid, report and plots moved to psto_mj.evaluation.
__all__ = [
    "CSV_COLUMNS",
    "Condition",
    "ControllerSpec",
    "EpisodeRecord",
    "Metrics",
    "build_parser",
    "episode_seed",
    "main",
    "run_grid",
    "summarize",
    "write_csv",
    "write_outputs",
    "write_plots",
    "write_report",
]

CONFIG_FLAGS = {
    "num_pursuers": "--team-sizes",
    "num_obstacles": "--obstacles",
    "evader_speed": "--speeds",
    "episode_steps": "--episode-steps",
}
"""TaskConfig fields set by this command's flags; errors in any other field come from --override."""


DEFAULT_GRID = {"speeds": "0.8,1.0,1.2,1.4,1.6", "obstacles": "0,3,6,9", "team_sizes": "2"}
"""The grid's axes when neither a flag nor ``--table`` sets them: the paper's Table I."""


def _apply_table(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Fill the controllers and the grid's axes from ``--table`` (axes given as flags win), else
    the axes from :data:`DEFAULT_GRID`."""
    table = TABLES.get(args.table or "", {})
    if table and args.controller:
        fail(parser, f"--table {args.table} sets the controllers ({table['controllers']}); drop --controller")
    if table:
        args.controller = [table["controllers"]]
        args.compare = True
    for axis, default in DEFAULT_GRID.items():
        if getattr(args, axis) is None:
            setattr(args, axis, table.get(axis, default))


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m psto_mj.evaluate`` argument parser."""
    from psto_mj.policies import RUNTIMES, controller_help
    from psto_mj.tasks.config import EVADER_SPEED_RANGE, MAX_OBSTACLES, MAX_PURSUERS

    p = argparse.ArgumentParser(
        prog="python -m psto_mj.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    help_ctrl = controller_help() + "; repeat the flag or give a comma list (required)"
    p.add_argument("--controller", action="append", default=[], metavar="NAME|PATH", help=help_ctrl)
    p.add_argument(
        "--table",
        choices=sorted(TABLES),
        help="one of the paper's tables: paper-1 = Table I (its nine methods: "
        f"{TABLES['paper-1']['controllers']}; 5 speeds x 4 obstacle counts, 2-vs-1), paper-2 = "
        "Table II (psto at 2.0 m/s, 0/3/6 obstacles, 2/3/4 pursuers); sets the controllers, the grid "
        "and --compare, and writes a figure per speed",
    )
    lo, hi = EVADER_SPEED_RANGE
    p.add_argument("--speeds", help=f"evader speeds in [{lo}, {hi}] m/s (default: {DEFAULT_GRID['speeds']})")
    p.add_argument(
        "--obstacles", help=f"obstacle counts, 0..{MAX_OBSTACLES} (default: {DEFAULT_GRID['obstacles']})"
    )
    p.add_argument(
        "--team-sizes", help=f"pursuers per team, 1..{MAX_PURSUERS} (default: {DEFAULT_GRID['team_sizes']})"
    )
    p.add_argument("--episodes", type=int, default=150, help="episodes per condition, >= 1 (default: 150)")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes (default: this machine's cores; with --backend ray, the cluster's CPUs)",
    )
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="where the workers run: processes on this machine, or Ray tasks (pip install "
        "psto_mj[ray]); the results are the same (default: %(default)s)",
    )
    p.add_argument(
        "--ray-address",
        metavar="HOST:PORT",
        help="with --backend ray: the cluster's head (ray start --head), or auto "
        "(default: start a local Ray instance with --workers CPUs)",
    )
    p.add_argument(
        "--protocol",
        choices=sorted(PROTOCOLS),
        default="onboard",
        help="onboard: every controller on its own sensing; paper: heuristics on exact states and "
        "the true obstacle boxes, as classical heuristics are usually evaluated (default: %(default)s)",
    )
    p.add_argument(
        "--runtime",
        choices=RUNTIMES,
        default="torch",
        help="what the learned controllers act through: torch, or ONNX Runtime (one thread; the "
        "same network to float rounding, about 1.4x faster a psto grid on 2 workers; a policy "
        "file uses its .onnx sibling when exported from it, else exports itself in memory) "
        "(default: %(default)s)",
    )
    p.add_argument("--out", type=Path, metavar="DIR", help="output directory (required)")
    p.add_argument("--compare", action="store_true", help="all controllers side by side in one table")
    p.add_argument("--seed", type=int, default=0, help="base seed of the episode layouts, >= 0 (default: 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary line")
    p.add_argument(
        "--failure-figures",
        type=int,
        default=0,
        metavar="N",
        help="draw the first N failed episodes of every controller and cell from above, with the "
        "render command of each, under OUT/failures/ (default: 0, none)",
    )
    adv = p.add_argument_group("advanced (tests, quick looks, other task settings)")
    adv.add_argument(
        "--episode-steps", type=int, metavar="N", help="time limit in policy steps (default: 300 = 30 s)"
    )
    add_override_flag(
        adv, "TaskConfig field, dotted, value as JSON or a bare string, e.g. lidar.noise=false (repeatable)"
    )
    adv.add_argument("--no-episodes", action="store_true", help="do not write episodes.jsonl and run.json")
    adv.add_argument(
        "--rebuild",
        type=Path,
        metavar="DIR",
        help="rewrite DIR's csv, report and plots from its episodes.jsonl",
    )
    adv.add_argument(
        "--merge",
        action="append",
        default=[],
        metavar="DIR[,DIR...]",
        help="write one report of runs made apart on the same grid (their results.csv and run.json; "
        "repeatable); with --table, they must hold the table's controllers",
    )
    return p


def _controller_specs(
    parser: argparse.ArgumentParser, values: list[str], protocol: str = "onboard", runtime: str = "torch"
) -> list[ControllerSpec]:
    """Build each controller once here, so that a bad name or file fails before any episode runs;
    ``protocol`` ``paper`` switches the heuristics' perception off (:data:`PROTOCOLS`); ``runtime``:
    what the learned ones act through."""
    from psto_mj.policies import ENSEMBLE_SEPARATOR, controller_names, make_controller
    from psto_mj.policies.base import flight_task

    names = [v.strip() for text in values for v in text.split(",")]
    if not names or not all(names):
        choices = ", ".join(controller_names())
        fail(parser, f"--controller: give one or more of {choices} or a .pt / .onnx policy path (comma list)")
    specs: list[ControllerSpec] = []
    for name in names:
        try:
            ctrl = make_controller(name, runtime)
        except (ValueError, OSError, KeyError) as err:  # PolicyLoadError is a ValueError
            fail(parser, f"--controller {name}: {err}")
        # An ensemble (A&B) is named and resolved member by member.
        members = [_spec_names(part.strip()) for part in name.split(ENSEMBLE_SEPARATOR)]
        label = ENSEMBLE_SEPARATOR.join(m.label for m in members)
        source = ENSEMBLE_SEPARATOR.join(m.source for m in members)
        learned, base = members[0].learned, members[0].base
        while label in {s.label for s in specs}:
            label += "'"
        # A policy perceives through the PSTO grid it was trained with, whatever the default is.
        # A controller with a task of its own (the 1-vs-1 ablation flies one pursuer) meets the
        # same layouts as the others: its rows keep the condition's team size.
        own = flight_task(ctrl)
        if protocol == "paper" and not learned:
            own = {"perception": False, **ctrl.task_overrides}
        column = paper_column(base, learned, getattr(ctrl, "kind", None))
        specs.append(ControllerSpec(label, source, column, json.dumps(own), runtime if learned else "torch"))
    return specs


class _SpecNames(NamedTuple):
    """How one controller spec is named: the label its rows carry, the spec a worker builds it
    from (a file by its absolute path: workers may run in another directory, or on another
    machine), whether it is learned, and its name without parameters or suffix."""

    label: str
    source: str
    learned: bool
    base: str


def _spec_names(name: str) -> _SpecNames:
    """The :class:`_SpecNames` of one controller spec (an ensemble's member, or a controller)."""
    from psto_mj.policies import controller_names, split_speed_suffix
    from psto_mj.policies.heuristics import is_heuristic, split_spec

    name, suffix = split_speed_suffix(name)  # NAME+full / NAME+mean: resolve NAME, keep the suffix
    learned = not is_heuristic(name)
    base, kind, params = split_spec(name)
    if learned and name.lower() not in controller_names():
        label, source = Path(name).stem, str(Path(name).resolve())
    elif not kind:
        label = source = name.lower()
    elif kind == "file":  # a tuning file
        params = str(Path(params).resolve())
        label, source = f"{base}@{Path(params).stem}", f"{base}@{params}"
    else:
        label, source = f"{base}@{'params' if kind == 'json' else params}", f"{base}@{params}"
    return _SpecNames(label + suffix, source + suffix, learned, base)


def _conditions(
    parser: argparse.ArgumentParser, args: argparse.Namespace, overrides: dict[str, Any]
) -> list[Condition]:
    """The grid, every condition validated by TaskConfig; its message names the flag at fault."""
    from psto_mj.tasks import make_config
    from psto_mj.tasks.config import EVADER_SPEED_RANGE, MAX_OBSTACLES, MAX_PURSUERS

    lo, hi = EVADER_SPEED_RANGE
    speeds = parse_list(parser, "--speeds", args.speeds, float, f"numbers in [{lo}, {hi}] m/s, e.g. 0.8,1.0")
    obstacles = parse_list(
        parser, "--obstacles", args.obstacles, int, f"integers 0..{MAX_OBSTACLES}, e.g. 0,3"
    )
    teams = parse_list(parser, "--team-sizes", args.team_sizes, int, f"integers 1..{MAX_PURSUERS}, e.g. 2,3")
    conds = [Condition(v, o, t) for t in teams for v in speeds for o in obstacles]
    for c in conds:
        try:
            make_config(c.team_size, c.obstacles, c.speed, **overrides)
        except (ValueError, TypeError) as err:
            fail(parser, flag_error(err, "TaskConfig", CONFIG_FLAGS, "--override"))
    return conds


def _backend(parser: argparse.ArgumentParser, args: argparse.Namespace) -> Backend:
    """The --backend and --ray-address flags; Ray's absence is a usage error naming its extra."""
    if args.ray_address and args.backend != "ray":
        fail(parser, "--ray-address: only with --backend ray")
    if args.backend == "ray":
        try:
            require_ray()
        except ImportError as err:
            fail(parser, str(err))
    return Backend(args.backend, args.ray_address or None)


def _rebuild(parser: argparse.ArgumentParser, args: argparse.Namespace, argv: list[str]) -> None:
    src: Path = args.rebuild
    try:
        run, specs, conds, records = read_run(src)
    except (OSError, ValueError, TypeError, KeyError) as err:
        fail(parser, f"--rebuild: {src} needs the run.json and episodes.jsonl of a run: {err}")
    run["rebuilt_by"] = "python -m psto_mj.evaluate " + shlex.join(argv)
    run["compare"] = run["compare"] or args.compare
    write_outputs(args.out or src, run, specs, conds, records)
    if not args.quiet:
        print(f"rebuilt {args.out or src} from {len(records)} episodes")


def _merge(parser: argparse.ArgumentParser, args: argparse.Namespace, argv: list[str]) -> None:
    if args.controller or args.rebuild is not None:
        fail(parser, "--merge: drop --controller and --rebuild (the runs to merge name their controllers)")
    if args.out is None:
        fail(parser, "--out: give the output directory of the merged report, e.g. --out results/table1")
    srcs = [Path(v.strip()) for text in args.merge for v in text.split(",") if v.strip()]
    order = TABLES[args.table]["controllers"].split(",") if args.table else []
    try:
        merged = merge_runs(srcs, order)
    except ValueError as err:
        fail(parser, f"--merge: {err}")
    if args.table:
        _apply_table(parser, args)
        grid = _conditions(parser, args, merged.run["overrides"])
        if set(grid) != set(merged.conds):
            fail(parser, f"--merge: the runs' grid is not that of --table {args.table}")
    run = {"command": "python -m psto_mj.evaluate " + shlex.join(argv)} | merged.run
    run |= {"table": args.table} if args.table else {}
    write_tables(args.out, run, merged.specs, merged.conds, merged.metrics)
    write_run(args.out, run, None)
    if not args.quiet:
        print(f"merged {len(srcs)} runs ({len(merged.specs)} controllers) into {args.out}/report.md")


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m psto_mj.evaluate``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.merge:
        return _merge(parser, args, argv)
    if args.rebuild is not None:
        return _rebuild(parser, args, argv)
    for flag, value, low in (
        ("--episodes", args.episodes, 1),
        ("--workers", args.workers, 1),
        ("--seed", args.seed, 0),
        ("--failure-figures", args.failure_figures, 0),
    ):
        if value is not None and value < low:
            fail(parser, f"{flag}: must be an integer >= {low}, got {value}")
    _apply_table(parser, args)
    backend = _backend(parser, args)
    try:
        overrides = parse_assignments(args.override, "--override")
    except ValueError as err:
        fail(parser, f"{err} (e.g. lidar.noise=false)")
    if args.episode_steps is not None:
        overrides["episode_steps"] = args.episode_steps
    conds = _conditions(parser, args, overrides)
    specs = _controller_specs(parser, args.controller, args.protocol, args.runtime)
    if args.out is None:
        fail(parser, "--out: give the output directory, e.g. --out results/eval")

    workers = args.workers if args.workers is not None or backend.is_ray else os.cpu_count() or 1
    t0 = time.perf_counter()
    try:
        records = run_grid(
            specs, conds, args.episodes, args.seed, workers, overrides, not args.quiet, backend
        )
    except ConnectionError as err:
        fail(parser, f"--ray-address: {err}")
    wall = time.perf_counter() - t0
    run = run_metadata(
        "python -m psto_mj.evaluate " + shlex.join(argv),
        specs,
        conds,
        episodes=args.episodes,
        seed=args.seed,
        overrides=overrides,
        compare=args.compare,
        workers=workers,
        wall_s=wall,
        n_records=len(records),
        backend=backend.name,
        protocol=args.protocol,
        table=args.table,
    )
    out: Path = args.out
    write_outputs(out, run, specs, conds, records)
    if not args.no_episodes:
        write_run(out, run, records)
    if args.failure_figures:
        from psto_mj.evaluation.figures import FOLDER, failure_figures

        figures = failure_figures(out, specs, records, overrides, args.failure_figures)
        if not args.quiet:
            print(f"drew {len(figures)} failed episodes in {out / FOLDER}/ (index.md: their render commands)")
        if not all(f.reproduced for f in figures):
            print("warning: some episodes ended otherwise when flown again (see index.md)", file=sys.stderr)
    if not args.quiet:
        rate = len(records) / wall
        print(
            f"{len(records)} episodes in {wall:.1f} s ({rate:.2f}/s); wrote {out}/results.csv and report.md"
        )


if __name__ == "__main__":
    main()
