"""Evaluate pursuers over a grid of conditions: ``python -m psto_mj.evaluate --help``.

Writes to DIR: ``results.csv`` (a row per controller and condition, SPEC §8's columns first),
``report.md`` (tables in the layout of the paper's Tables I and II, the paper's figures as
labelled reference columns), ``success_rate.png`` and ``capture_time.png``, and
``episodes.jsonl`` + ``run.json``, from which ``--rebuild DIR`` rewrites the others.

An episode's seed depends only on (speed, obstacles, team size, episode index, --seed), so
every controller meets the same initial layouts (a paired comparison) and results.csv is
the same byte for byte whatever --workers is. A worker builds one environment per condition
and reseeds it per episode: compiling the MuJoCo model costs about as much as an episode.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import shlex
import sys
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from psto_mj.cli import fail
from psto_mj.evaluation.metrics import ConditionMetrics, aggregate
from psto_mj.evaluation.paper import paper_column, paper_value

CSV_COLUMNS = [
    *("controller", "speed", "obstacles", "team_size", "episodes", "success_rate", "sr_ci_low"),
    *("sr_ci_high", "capture_time_mean", "capture_time_std", "collisions", "escapes", "timeouts", "errors"),
]
"""SPEC §8's columns in order, then ``errors`` (episodes ended by a physics error)."""
CHUNK = 5
"""Episodes per job sent to a worker: small enough to balance the load and show progress."""
ENV_CACHE = 3
"""Environments a worker keeps; jobs go out condition by condition, so few are live at once."""

Metrics = dict[tuple[str, "Condition"], ConditionMetrics]


@dataclass(frozen=True)
class Condition:
    """One cell of the grid."""

    speed: float
    obstacles: int
    team_size: int


@dataclass(frozen=True)
class ControllerSpec:
    """A controller as the tables name it, what builds it, and the paper's column for it."""

    label: str
    source: str
    """What :func:`psto_mj.policies.make_controller` takes: a name or a policy path."""
    paper: str | None = None
    task_overrides: str = "{}"
    """TaskConfig overrides (JSON) the controller needs, e.g. the PSTO grid a policy was trained with."""


@dataclass
class EpisodeRecord:
    """One evaluated episode (a line of ``episodes.jsonl``)."""

    controller: str
    speed: float
    obstacles: int
    team_size: int
    episode: int
    seed: int
    outcome: str
    steps: int
    episode_return: float
    collided_with: list[str] = dataclasses.field(default_factory=list)

    @property
    def condition(self) -> Condition:
        return Condition(self.speed, self.obstacles, self.team_size)


def episode_seed(cond: Condition, episode: int, base_seed: int = 0) -> int:
    """The seed of episode ``episode`` in ``cond``: independent of the controller and the worker."""
    entropy = [base_seed, round(cond.speed * 1000), cond.obstacles, cond.team_size, episode]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


# ---------------------------------------------------------------------------- running episodes
@dataclass(frozen=True)
class _Job:
    controller: ControllerSpec
    condition: Condition
    episodes: tuple[int, ...]
    base_seed: int
    overrides: str
    """JSON of the run's TaskConfig overrides (hashable, picklable)."""


_ENVS: OrderedDict = OrderedDict()
_CONTROLLERS: dict[str, Any] = {}


def _init_worker(learned: bool) -> None:
    if learned:  # one process per core already: torch's own threads would oversubscribe
        import torch

        torch.set_num_threads(1)


def _run_job(job: _Job) -> list[EpisodeRecord]:
    from psto_mj.evaluation.rollout import run_episode
    from psto_mj.policies import make_controller
    from psto_mj.tasks import make_config, make_env

    cond, spec = job.condition, job.controller
    key = (cond, job.overrides, spec.task_overrides)
    if key not in _ENVS:
        if len(_ENVS) >= ENV_CACHE:
            _ENVS.popitem(last=False)[1].close()
        overrides = {**json.loads(job.overrides), **json.loads(spec.task_overrides)}
        cfg = make_config(cond.team_size, cond.obstacles, cond.speed, **overrides)
        _ENVS[key] = make_env(config=cfg, seed=0)
    _ENVS.move_to_end(key)
    if spec.source not in _CONTROLLERS:
        _CONTROLLERS[spec.source] = make_controller(spec.source)
    env, controller = _ENVS[key], _CONTROLLERS[spec.source]
    out = []
    for ep in job.episodes:
        seed = episode_seed(cond, ep, job.base_seed)
        r = run_episode(env, controller, seed=seed)
        fields = (r.outcome, r.steps, round(r.episode_return, 4), r.collided_with)
        out.append(EpisodeRecord(spec.label, *dataclasses.astuple(cond), ep, seed, *fields))
    return out


def run_grid(
    controllers: Sequence[ControllerSpec],
    conditions: Sequence[Condition],
    episodes: int,
    base_seed: int = 0,
    workers: int = 1,
    overrides: dict[str, Any] | None = None,
    progress: bool = False,
) -> list[EpisodeRecord]:
    """Run every controller ``episodes`` times in every condition; the records in grid order.

    ``workers == 1`` runs in this process; more start "spawn" processes (a fresh interpreter
    is the safe choice with MuJoCo, numba and GL state). The order of the result never
    depends on which worker finished first.
    """
    from tqdm import tqdm

    from psto_mj.policies.heuristics import HEURISTICS

    ov = json.dumps(overrides or {}, sort_keys=True)
    # Condition-major, so that the controllers of a condition reuse a worker's environment.
    jobs = [
        _Job(c, cond, tuple(range(i, min(i + CHUNK, episodes))), base_seed, ov)
        for cond in conditions
        for c in controllers
        for i in range(0, episodes, CHUNK)
    ]
    total = episodes * len(conditions) * len(controllers)
    bar = tqdm(total=total, unit="ep", disable=not progress, smoothing=0.05, file=sys.stderr)
    learned = any(c.source not in HEURISTICS for c in controllers)
    records: list[EpisodeRecord] = []
    try:
        if workers == 1:
            _init_worker(learned)
            for out in map(_run_job, jobs):
                records += out
                bar.update(len(out))
            _ENVS.clear()  # a caller in this process should not keep the environments alive
            _CONTROLLERS.clear()
        else:
            with mp.get_context("spawn").Pool(min(workers, len(jobs)), _init_worker, (learned,)) as pool:
                for out in pool.imap_unordered(_run_job, jobs):
                    records += out
                    bar.update(len(out))
    finally:
        bar.close()
    order = {c.label: i for i, c in enumerate(controllers)}
    cond_order = {c: i for i, c in enumerate(conditions)}
    records.sort(key=lambda r: (order[r.controller], cond_order[r.condition], r.episode))
    return records


def summarize(
    controllers: Sequence[ControllerSpec], conditions: Sequence[Condition], records: Sequence[EpisodeRecord]
) -> Metrics:
    """Metrics per (controller label, condition), in controller then grid order."""
    groups: dict[tuple[str, Condition], list[EpisodeRecord]] = {
        (c.label, cond): [] for c in controllers for cond in conditions
    }
    for r in records:
        groups[(r.controller, r.condition)].append(r)
    return {k: aggregate(v) for k, v in groups.items()}


# ---------------------------------------------------------------------------- outputs
def _speed(v: float) -> str:
    return repr(float(v))  # shortest round-trip form: 0.8, 1.0, 1.25 (the paper writes 1.0)


def _num(x: float, digits: int) -> str:
    return "" if np.isnan(x) else f"{x:.{digits}f}"


def write_csv(path: Path, metrics: Metrics) -> None:
    """``results.csv``: fixed number formats, so that equal runs give equal bytes; nan is blank."""
    lines = [",".join(CSV_COLUMNS)]
    for (label, c), m in metrics.items():
        rates = (_num(x, 6) for x in (m.success_rate, m.sr_ci_low, m.sr_ci_high))
        times = (_num(x, 3) for x in (m.capture_time_mean, m.capture_time_std))
        counts = (m.collisions, m.escapes, m.timeouts, m.errors)
        row = [label, _speed(c.speed), c.obstacles, c.team_size, m.episodes, *rates, *times, *counts]
        lines.append(",".join(map(str, row)))
    path.write_text("\n".join(lines) + "\n")


def _sr(m: ConditionMetrics) -> str:
    if not m.episodes:
        return "-"
    return f"{100 * m.success_rate:.1f} [{100 * m.sr_ci_low:.1f}, {100 * m.sr_ci_high:.1f}]"


def _ct(x: float | None) -> str:
    return "-" if x is None or np.isnan(x) else f"{x:.1f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(r) + " |" for r in rows] + [""]


def _reference(spec: ControllerSpec, c: Condition) -> tuple[float, float | None] | None:
    return paper_value(spec.paper, c.speed, c.obstacles, c.team_size) if spec.paper else None


def _outside(m: ConditionMetrics, paper_sr: float) -> bool:
    """Whether the paper's SR (%) lies outside our 95 % interval."""
    return bool(m.episodes) and not m.sr_ci_low - 1e-9 <= paper_sr / 100 <= m.sr_ci_high + 1e-9


def _paper_cells(spec: ControllerSpec, c: Condition, m: ConditionMetrics) -> list[str]:
    """Paper SR, our SR - paper SR (pp; * where the paper is outside our CI), paper CT, our CT - paper CT."""
    ref = _reference(spec, c)
    if ref is None:
        return ["n/a"] * 4
    sr, ct = ref
    d_sr = f"{100 * m.success_rate - sr:+.1f}{' *' if _outside(m, sr) else ''}" if m.episodes else "-"
    d_ct = "-" if ct is None or np.isnan(m.capture_time_mean) else f"{m.capture_time_mean - ct:+.1f}"
    return [f"{sr:.1f}", d_sr, _ct(ct), d_ct]


def _grid_table(
    specs: Sequence[ControllerSpec], conds: Sequence[Condition], metrics: Metrics, paper: bool, table_ii: bool
) -> list[str]:
    """Table I layout (rows speed x obstacles) or Table II layout (rows obstacles x team size)."""
    header = ["Obs.", "Team"] if table_ii else ["Speed", "Obs."]
    for s in specs:
        header += [f"{s.label} SR %", f"{s.label} CT"]
        if paper and s.paper:
            header += [f"paper: {s.paper} SR", "Δ SR (pp)", f"paper: {s.paper} CT", "Δ CT"]
    key = (lambda c: (c.obstacles, c.team_size)) if table_ii else (lambda c: (c.speed, c.obstacles))
    rows = []
    for c in sorted(conds, key=key):
        row = [str(c.obstacles), f"{c.team_size}-vs-1"] if table_ii else [_speed(c.speed), str(c.obstacles)]
        for s in specs:
            m = metrics[(s.label, c)]
            row += [_sr(m), _ct(m.capture_time_mean)]
            if paper and s.paper:
                row += _paper_cells(s, c, m)
        rows.append(row)
    return _table(header, rows)


def _agreement(spec: ControllerSpec, conds: Sequence[Condition], metrics: Metrics) -> str:
    """One line: how many paper SRs fall in our CI, mean |Δ SR| and mean Δ CT over the paper's cells."""
    pairs = [(metrics[(spec.label, c)], _reference(spec, c)) for c in conds]
    pairs = [(m, ref) for m, ref in pairs if ref is not None and m.episodes]
    if not pairs:
        return f"{spec.label}: the paper has none of these cells."
    inside = sum(not _outside(m, ref[0]) for m, ref in pairs)
    d_sr = np.mean([abs(100 * m.success_rate - ref[0]) for m, ref in pairs])
    d_ct = [m.capture_time_mean - ref[1] for m, ref in pairs if ref[1] is not None]
    d_ct = [d for d in d_ct if not np.isnan(d)]
    ct = f", mean Δ CT {np.mean(d_ct):+.1f} steps over {len(d_ct)} cells" if d_ct else ""
    return (
        f"{spec.label} vs paper: {spec.paper}: the paper's SR lies in our 95 % interval in {inside} of "
        f"{len(pairs)} cells; mean |Δ SR| {d_sr:.1f} pp{ct}."
    )


def write_report(
    path: Path,
    run: dict[str, Any],
    specs: Sequence[ControllerSpec],
    conds: Sequence[Condition],
    metrics: Metrics,
    plots: Sequence[str],
) -> None:
    """``report.md``: command and settings, Table I / II layouts, the paper's figures, outcome counts."""
    speeds = sorted({c.speed for c in conds})
    teams = sorted({c.team_size for c in conds})
    lines = [f"# Pursuit evaluation: {', '.join(s.label for s in specs)}", "", "```", run["command"], "```"]
    if run.get("rebuilt_by"):
        lines += ["", f"Outputs rebuilt from `episodes.jsonl` by `{run['rebuilt_by']}`."]
    steps, wall = run["episode_steps"], run["wall_s"]
    settings = [
        ("controllers", "; ".join(f"{s.label} = `{s.source}`" for s in specs)),
        ("evader speeds (m/s)", ", ".join(map(_speed, speeds))),
        ("obstacles", ", ".join(str(v) for v in sorted({c.obstacles for c in conds}))),
        ("team sizes", ", ".join(str(v) for v in teams)),
        ("episodes per condition, seed", f"{run['episodes']}, {run['seed']}"),
        ("time limit", f"{steps} policy steps ({steps * run['control_dt']:g} s)"),
        ("task overrides", ", ".join(f"{k}={v}" for k, v in run["overrides"].items()) or "none"),
        ("workers, wall-clock", f"{run['workers']}, {wall:.0f} s ({run['episodes_per_s']:.2f} episodes/s)"),
        ("psto_mj version", run["version"]),
    ]
    lines += [""] + _table(["setting", "value"], settings)
    lines += [
        "SR: success rate in % (capture within the time limit) with its 95 % Wilson interval; CT: mean "
        'capture time in policy steps (0.1 s) over successful episodes, "-" without any. Every controller '
        "meets the same initial layouts (seeds depend on the condition and the episode index only).",
        "",
    ]
    compare = run["compare"]
    for group in [list(specs)] if compare else [[s] for s in specs]:
        title = "" if compare else f" — {group[0].label}"
        for team in teams:
            lines += [f"## Table I layout, {team}-vs-1{title}", ""]
            cs = [c for c in conds if c.team_size == team]
            lines += _grid_table(group, cs, metrics, paper=not compare, table_ii=False)
        for v in speeds if len(teams) > 1 else []:
            lines += [f"## Table II layout, evader at {_speed(v)} m/s{title}", ""]
            cs = [c for c in conds if c.speed == v]
            lines += _grid_table(group, cs, metrics, paper=not compare, table_ii=True)
    referenced = [s for s in specs if any(_reference(s, c) for c in conds)]
    if compare and referenced:
        lines += ["## Against the paper", ""]
        for s in referenced:
            lines += [f"### {s.label} vs paper: {s.paper}", ""]
            for team in teams:
                cs = [c for c in conds if c.team_size == team and _reference(s, c)]
                lines += [f"{team}-vs-1:", ""] + _grid_table([s], cs, metrics, True, False) if cs else []
    if referenced:
        lines += [f"- {_agreement(s, conds, metrics)}" for s in referenced]
        lines += [
            "",
            "Paper columns: its Table I (2-vs-1) and Table II (PSTO at 2.0 m/s); Δ = ours − paper; `*`: "
            "the paper's SR lies outside our 95 % interval; n/a: the paper has no such cell.",
            "",
        ]
    lines += ["## Outcomes", ""]
    header = ["controller", "team", "speed", "obs.", "episodes", "captures", "CT mean ± std"]
    header += ["collisions", "escapes", "timeouts", "errors"]
    rows = []
    for s in specs:
        for c in conds:
            m = metrics[(s.label, c)]
            ct = (
                "-"
                if np.isnan(m.capture_time_mean)
                else f"{m.capture_time_mean:.1f} ± {_ct(m.capture_time_std)}"
            )
            counts = (m.episodes, m.captures, ct, m.collisions, m.escapes, m.timeouts, m.errors)
            rows.append(
                [s.label, f"{c.team_size}-vs-1", _speed(c.speed), str(c.obstacles), *map(str, counts)]
            )
    lines += _table(header, rows)
    lines += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    path.write_text("\n".join(lines))


def _series(kind: str, ms: Sequence[ConditionMetrics]) -> tuple[np.ndarray, np.ndarray]:
    """Values and error bars of a plot line: SR % with its CI, or CT with its std."""
    if kind == "success_rate":
        sr = np.array([m.success_rate for m in ms])
        bounds = np.array([[m.sr_ci_low for m in ms], [m.sr_ci_high for m in ms]])
        return 100 * sr, 100 * np.abs(bounds - sr)
    return np.array([m.capture_time_mean for m in ms]), np.array([m.capture_time_std for m in ms])


def write_plots(
    out: Path, specs: Sequence[ControllerSpec], conds: Sequence[Condition], metrics: Metrics
) -> list[str]:
    """SR (95 % CI bars) and CT (± std bars) against evader speed; a panel per obstacle count and team
    size, a line per controller, the paper's figures dashed in the same colour. Returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    teams = sorted({c.team_size for c in conds})
    obstacles = sorted({c.obstacles for c in conds})
    speeds = np.array(sorted({c.speed for c in conds}))
    files = []
    for kind, ylabel in (("success_rate", "success rate (%)"), ("capture_time", "capture time (steps)")):
        size = (3.2 * len(obstacles) + 1, 2.8 * len(teams) + 0.8)
        fig, axes = plt.subplots(
            len(teams), len(obstacles), squeeze=False, sharex=True, sharey=True, figsize=size
        )
        legend: dict[str, Any] = {}
        for (ti, team), (oi, obs) in ((t, o) for t in enumerate(teams) for o in enumerate(obstacles)):
            ax = axes[ti][oi]
            for k, s in enumerate(specs):
                y, err = _series(kind, [metrics[(s.label, Condition(v, obs, team))] for v in speeds])
                dodge = 0.012 * (k - (len(specs) - 1) / 2)  # so that equal values do not hide each other
                style = {"color": f"C{k}", "marker": "o", "ms": 4, "capsize": 3}
                legend[s.label] = ax.errorbar(speeds + dodge, y, yerr=np.nan_to_num(err), **style)
                refs = [_reference(s, Condition(v, obs, team)) or (None, None) for v in speeds]
                yr = np.array([r[kind == "capture_time"] for r in refs], dtype=float)  # None -> nan
                if not np.isnan(yr).all():
                    (legend[f"paper: {s.paper}"],) = ax.plot(speeds, yr, color=f"C{k}", ls="--", marker="x")
            ax.set_title(f"{team}-vs-1, {obs} obstacles", fontsize=9)
            ax.grid(alpha=0.3)
            if ti == len(teams) - 1:
                ax.set_xlabel("evader speed (m/s)")
            if oi == 0:
                ax.set_ylabel(ylabel)
        ncol = min(len(legend), 6)
        fig.legend(legend.values(), legend.keys(), loc="lower center", ncol=ncol, fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0.1 if len(teams) == 1 else 0.05, 1, 1))
        fig.savefig(out / f"{kind}.png", dpi=110)
        plt.close(fig)
        files.append(f"{kind}.png")
    return files


def write_outputs(
    out: Path,
    run: dict[str, Any],
    specs: Sequence[ControllerSpec],
    conds: Sequence[Condition],
    records: Sequence[EpisodeRecord],
) -> None:
    """results.csv, the plots and report.md from the episode records."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = summarize(specs, conds, records)
    write_csv(out / "results.csv", metrics)
    plots = write_plots(out, specs, conds, metrics)
    write_report(out / "report.md", run, specs, conds, metrics, plots)


# ---------------------------------------------------------------------------- command line
def _parse_list(parser: argparse.ArgumentParser, flag: str, text: str, kind: type, allowed: str) -> list:
    """Sorted unique values of a comma list; an empty or malformed one is a usage error."""
    items = [t.strip() for t in text.split(",")]
    if any(not t for t in items):
        fail(parser, f"{flag}: empty list or empty item in {text!r}; give comma-separated {allowed}")
    values = []
    for t in items:
        try:
            values.append(kind(t))
        except ValueError:
            fail(
                parser, f"{flag}: {t!r} is not {'an integer' if kind is int else 'a number'}; give {allowed}"
            )
    return sorted(set(values))


def _override_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text  # a bare string, e.g. predictor=lstm


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m psto_mj.evaluate`` argument parser."""
    from psto_mj.policies import controller_help
    from psto_mj.tasks.config import EVADER_SPEED_RANGE, MAX_OBSTACLES, MAX_PURSUERS

    p = argparse.ArgumentParser(
        prog="python -m psto_mj.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    help_ctrl = controller_help() + "; repeat the flag or give a comma list (required)"
    p.add_argument("--controller", action="append", default=[], metavar="NAME|PATH", help=help_ctrl)
    lo, hi = EVADER_SPEED_RANGE
    p.add_argument(
        "--speeds",
        default="0.8,1.0,1.2,1.4,1.6",
        help=f"evader speeds in [{lo}, {hi}] m/s (default: %(default)s)",
    )
    p.add_argument(
        "--obstacles", default="0,3,6,9", help=f"obstacle counts, 0..{MAX_OBSTACLES} (default: %(default)s)"
    )
    p.add_argument(
        "--team-sizes", default="2", help=f"pursuers per team, 1..{MAX_PURSUERS} (default: %(default)s)"
    )
    p.add_argument("--episodes", type=int, default=150, help="episodes per condition, >= 1 (default: 150)")
    p.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1, help="worker processes (default: cores)"
    )
    p.add_argument("--out", type=Path, metavar="DIR", help="output directory (required)")
    p.add_argument("--compare", action="store_true", help="all controllers side by side in one table")
    p.add_argument("--seed", type=int, default=0, help="base seed of the episode layouts, >= 0 (default: 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary line")
    adv = p.add_argument_group("advanced (tests, quick looks, other task settings)")
    adv.add_argument(
        "--episode-steps", type=int, metavar="N", help="time limit in policy steps (default: 300 = 30 s)"
    )
    adv.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="TaskConfig field, dotted, value as JSON or a bare string, e.g. lidar.noise=false (repeatable)",
    )
    adv.add_argument("--no-episodes", action="store_true", help="do not write episodes.jsonl and run.json")
    adv.add_argument(
        "--rebuild",
        type=Path,
        metavar="DIR",
        help="rewrite DIR's csv, report and plots from its episodes.jsonl",
    )
    return p


def _controller_specs(parser: argparse.ArgumentParser, values: list[str]) -> list[ControllerSpec]:
    """Build each controller once here, so that a bad name or file fails before any episode runs."""
    from psto_mj.policies import controller_names, make_controller
    from psto_mj.policies.heuristics import HEURISTICS
    from psto_mj.tasks.config import TaskConfig

    names = [v.strip() for text in values for v in text.split(",")]
    if not names or not all(names):
        choices = ", ".join(controller_names())
        fail(parser, f"--controller: give one or more of {choices} or a .pt / .onnx policy path (comma list)")
    specs: list[ControllerSpec] = []
    for name in names:
        try:
            ctrl = make_controller(name)
        except (ValueError, OSError, KeyError) as err:  # PolicyLoadError is a ValueError
            fail(parser, f"--controller {name}: {err}")
        learned = name.lower() not in HEURISTICS
        path = learned and name.lower() != "psto"
        label = Path(name).stem if path else name.lower()
        while label in {s.label for s in specs}:
            label += "'"
        psto = getattr(ctrl, "psto", None)
        # A policy perceives through the PSTO grid it was trained with, whatever the default is.
        own = {"psto": dataclasses.asdict(psto)} if learned and psto and psto != TaskConfig().psto else {}
        source = str(Path(name).resolve()) if path else name.lower()
        specs.append(ControllerSpec(label, source, paper_column(name, learned), json.dumps(own)))
    return specs


def _conditions(
    parser: argparse.ArgumentParser, args: argparse.Namespace, overrides: dict
) -> list[Condition]:
    """The grid, every condition validated by TaskConfig; its message names the flag at fault."""
    from psto_mj.tasks import make_config
    from psto_mj.tasks.config import EVADER_SPEED_RANGE, MAX_OBSTACLES, MAX_PURSUERS

    lo, hi = EVADER_SPEED_RANGE
    speeds = _parse_list(parser, "--speeds", args.speeds, float, f"numbers in [{lo}, {hi}] m/s, e.g. 0.8,1.0")
    obstacles = _parse_list(
        parser, "--obstacles", args.obstacles, int, f"integers 0..{MAX_OBSTACLES}, e.g. 0,3"
    )
    teams = _parse_list(parser, "--team-sizes", args.team_sizes, int, f"integers 1..{MAX_PURSUERS}, e.g. 2,3")
    flags = {"num_pursuers": "--team-sizes", "num_obstacles": "--obstacles", "evader_speed": "--speeds"}
    flags["episode_steps"] = "--episode-steps"
    conds = [Condition(v, o, t) for t in teams for v in speeds for o in obstacles]
    for c in conds:
        try:
            make_config(c.team_size, c.obstacles, c.speed, **overrides)
        except (ValueError, TypeError) as err:
            flag = next((f for k, f in flags.items() if f"TaskConfig.{k} " in str(err)), "--override")
            fail(parser, f"{flag}: {err}")
    return conds


def _rebuild(parser: argparse.ArgumentParser, args: argparse.Namespace, argv: list[str]) -> None:
    src: Path = args.rebuild
    try:
        run = json.loads((src / "run.json").read_text())
        lines = (src / "episodes.jsonl").read_text().splitlines()
        records = [EpisodeRecord(**json.loads(line)) for line in lines if line.strip()]
    except (OSError, ValueError, TypeError) as err:
        fail(parser, f"--rebuild: {src} needs the run.json and episodes.jsonl of a run: {err}")
    specs = [ControllerSpec(s["label"], s["source"], s["paper"]) for s in run["controllers"]]
    conds = [Condition(*c) for c in run["conditions"]]
    run["rebuilt_by"] = "python -m psto_mj.evaluate " + shlex.join(argv)
    run["compare"] = run["compare"] or args.compare
    write_outputs(args.out or src, run, specs, conds, records)
    if not args.quiet:
        print(f"rebuilt {args.out or src} from {len(records)} episodes")


def _version() -> str:
    """The package version, and the git commit of its checkout if there is one (results change with it)."""
    import subprocess

    import psto_mj

    here = Path(psto_mj.__file__).parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True
        )
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=here, capture_output=True, text=True)
    except OSError:
        return psto_mj.__version__
    if rev.returncode:
        return psto_mj.__version__
    note = ", uncommitted changes" if dirty.stdout.strip() else ""
    return f"{psto_mj.__version__} (git {rev.stdout.strip()}{note})"


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m psto_mj.evaluate``."""
    from psto_mj.tasks import make_config

    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.rebuild is not None:
        return _rebuild(parser, args, argv)
    for flag, value, low in (
        ("--episodes", args.episodes, 1),
        ("--workers", args.workers, 1),
        ("--seed", args.seed, 0),
    ):
        if value < low:
            fail(parser, f"{flag}: must be an integer >= {low}, got {value}")
    overrides: dict[str, Any] = {}
    for item in args.override:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            fail(parser, f"--override: expected KEY=VALUE (e.g. lidar.noise=false), got {item!r}")
        overrides[key.strip()] = _override_value(value.strip())
    if args.episode_steps is not None:
        overrides["episode_steps"] = args.episode_steps
    conds = _conditions(parser, args, overrides)
    specs = _controller_specs(parser, args.controller)
    if args.out is None:
        fail(parser, "--out: give the output directory, e.g. --out results/eval")

    t0 = time.perf_counter()
    records = run_grid(specs, conds, args.episodes, args.seed, args.workers, overrides, not args.quiet)
    wall = time.perf_counter() - t0
    cfg = make_config(**overrides)
    run = {
        "command": "python -m psto_mj.evaluate " + shlex.join(argv),
        "controllers": [{"label": s.label, "source": s.source, "paper": s.paper} for s in specs],
        "conditions": [dataclasses.astuple(c) for c in conds],
        "episodes": args.episodes,
        "seed": args.seed,
        "overrides": overrides,
        "compare": args.compare,
        "episode_steps": cfg.episode_steps,
        "control_dt": cfg.control_dt,
        "workers": args.workers,
        "wall_s": wall,
        "episodes_per_s": len(records) / wall,
        "version": _version(),
    }
    out: Path = args.out
    write_outputs(out, run, specs, conds, records)
    if not args.no_episodes:
        with open(out / "episodes.jsonl", "w") as f:
            f.writelines(json.dumps(dataclasses.asdict(r), separators=(",", ":")) + "\n" for r in records)
        (out / "run.json").write_text(json.dumps(run, indent=1) + "\n")
    if not args.quiet:
        rate = len(records) / wall
        print(
            f"{len(records)} episodes in {wall:.1f} s ({rate:.2f}/s); wrote {out}/results.csv and report.md"
        )


if __name__ == "__main__":
    main()
