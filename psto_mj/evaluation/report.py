"""What an evaluation run writes: ``results.csv``, ``report.md``, ``episodes.jsonl`` and ``run.json``.

Number formats are fixed, so that equal runs give equal bytes. ``episodes.jsonl`` and
``run.json`` (the run's settings, see :func:`run_metadata`) hold everything the other outputs are
computed from, so :func:`read_run` + :func:`write_outputs` can rewrite them later.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from psto_mj.evaluation.grid import Condition, ControllerSpec, EpisodeRecord, Metrics, summarize
from psto_mj.evaluation.metrics import ConditionMetrics
from psto_mj.evaluation.paper import CT_TOLERANCE, ct_matches
from psto_mj.evaluation.plots import write_plots, write_speed_plots

CSV_COLUMNS = [
    *("controller", "speed", "obstacles", "team_size", "episodes", "success_rate", "sr_ci_low"),
    *("sr_ci_high", "capture_time_mean", "capture_time_std", "collisions", "escapes", "timeouts", "errors"),
]
"""The columns of ``results.csv`` in order; ``errors`` counts episodes ended by a physics error."""


def _speed(v: float) -> str:
    return repr(float(v))  # shortest round-trip form: 0.8, 1.0, 1.25 (the paper writes 1.0)


def _num(x: float, digits: int) -> str:
    return "" if np.isnan(x) else f"{x:.{digits}f}"


# ---------------------------------------------------------------------------- results.csv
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


def read_csv(path: Path) -> Metrics:
    """What :func:`write_csv` wrote: the metrics per (controller label, condition); writing them
    again gives the same bytes. Raises ``OSError``, ``ValueError`` or ``KeyError`` on other files."""
    lines = path.read_text().splitlines()
    if not lines or lines[0].split(",") != CSV_COLUMNS:
        raise ValueError(f"{path} is not a results.csv (its header is not {','.join(CSV_COLUMNS)})")
    metrics: Metrics = {}
    for line in lines[1:]:
        row = dict(zip(CSV_COLUMNS, line.split(","), strict=True))
        real = {k: float(row[k]) if row[k] else float("nan") for k in CSV_COLUMNS[5:10]}
        count = {k: int(row[k]) for k in ("episodes", *CSV_COLUMNS[10:])}
        captures = 0 if np.isnan(real["success_rate"]) else round(real["success_rate"] * count["episodes"])
        cond = Condition(float(row["speed"]), int(row["obstacles"]), int(row["team_size"]))
        metrics[(row["controller"], cond)] = ConditionMetrics(captures=captures, **count, **real)
    return metrics


# ---------------------------------------------------------------------------- report.md
def _sr(m: ConditionMetrics) -> str:
    if not m.episodes:
        return "-"
    return f"{100 * m.success_rate:.1f} [{100 * m.sr_ci_low:.1f}, {100 * m.sr_ci_high:.1f}]"


def _ct(x: float | None) -> str:
    return "-" if x is None or np.isnan(x) else f"{x:.1f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(r) + " |" for r in rows] + [""]


def _outside(m: ConditionMetrics, paper_sr: float) -> bool:
    """Whether the paper's SR (%) lies outside our 95 % interval."""
    return bool(m.episodes) and not m.sr_ci_low - 1e-9 <= paper_sr / 100 <= m.sr_ci_high + 1e-9


def _paper_cells(spec: ControllerSpec, c: Condition, m: ConditionMetrics) -> list[str]:
    """Paper SR, our SR - paper SR (pp; * where the paper is outside our CI), paper CT, our CT -
    paper CT (steps and %; † where it is more than CT_TOLERANCE from the paper's)."""
    ref = spec.reference(c)
    if ref is None:
        return ["n/a"] * 4
    sr, ct = ref
    d_sr = f"{100 * m.success_rate - sr:+.1f}{' *' if _outside(m, sr) else ''}" if m.episodes else "-"
    d_ct = "-"
    if ct is not None and not np.isnan(m.capture_time_mean):
        mark = "" if ct_matches(m.capture_time_mean, ct) else " †"
        d_ct = f"{m.capture_time_mean - ct:+.1f} ({100 * (m.capture_time_mean / ct - 1):+.1f} %){mark}"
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
    pairs = [(metrics[(spec.label, c)], spec.reference(c)) for c in conds]
    pairs = [(m, ref) for m, ref in pairs if ref is not None and m.episodes]
    if not pairs:
        return f"{spec.label}: the paper has none of these cells."
    inside = sum(not _outside(m, ref[0]) for m, ref in pairs)
    d_sr = np.mean([abs(100 * m.success_rate - ref[0]) for m, ref in pairs])
    timed = [(m.capture_time_mean, ref[1]) for m, ref in pairs if ref[1] is not None]
    timed = [(ours, theirs) for ours, theirs in timed if not np.isnan(ours)]
    ct = ""
    if timed:
        close = sum(ct_matches(ours, theirs) for ours, theirs in timed)
        ct = (
            f", mean Δ CT {np.mean([ours - theirs for ours, theirs in timed]):+.1f} steps over "
            f"{len(timed)} cells, CT within {100 * CT_TOLERANCE:.0f} % of the paper's in {close} of them"
        )
    return (
        f"{spec.label} vs paper: {spec.paper}: the paper's SR lies in our 95 % interval in {inside} of "
        f"{len(pairs)} cells; mean |Δ SR| {d_sr:.1f} pp{ct}."
    )


def _workers(run: dict[str, Any]) -> str:
    """The run's workers and, on Ray, the backend (run.json before --backend has none: local)."""
    if run.get("backend", "local") != "ray":
        return str(run["workers"])
    workers = run["workers"] or "the cluster's CPUs"  # --workers left out: as many as it has
    return f"{workers} (ray)"


_RUNTIME_NOTES = {"torch": "", "onnx": " (on ONNX Runtime)"}
"""How the settings table marks what a learned controller acted through (torch: unmarked)."""


def _settings(run: dict[str, Any], specs: Sequence[ControllerSpec], conds: Sequence[Condition]) -> list[str]:
    """The table of the run's settings."""
    steps, wall = run["episode_steps"], run["wall_s"]
    settings = [
        ("controllers", "; ".join(f"{s.label} = `{s.source}`{_RUNTIME_NOTES[s.runtime]}" for s in specs)),
        ("evader speeds (m/s)", ", ".join(map(_speed, sorted({c.speed for c in conds})))),
        ("obstacles", ", ".join(str(v) for v in sorted({c.obstacles for c in conds}))),
        ("team sizes", ", ".join(str(v) for v in sorted({c.team_size for c in conds}))),
        ("episodes per condition, seed", f"{run['episodes']}, {run['seed']}"),
        ("time limit", f"{steps} policy steps ({steps * run['control_dt']:g} s)"),
        ("task overrides", ", ".join(f"{k}={v}" for k, v in run["overrides"].items()) or "none"),
        ("protocol", PROTOCOLS[run.get("protocol", "onboard")]),
        ("workers, wall-clock", f"{_workers(run)}, {wall:.0f} s ({run['episodes_per_s']:.2f} episodes/s)"),
        ("psto_mj version", run["version"]),
    ]
    return _table(["setting", "value"], settings)


def _outcomes(specs: Sequence[ControllerSpec], conds: Sequence[Condition], metrics: Metrics) -> list[str]:
    """The table of outcome counts per controller and condition."""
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
    return _table(header, rows)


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
    for part in run.get("merged_from", []):
        lines += ["", f"Merged from `{part['dir']}` ({', '.join(part['controllers'])}): `{part['command']}`"]
    lines += [""] + _settings(run, specs, conds)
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
    referenced = [s for s in specs if any(s.reference(c) for c in conds)]
    if compare and referenced:
        lines += ["## Against the paper", ""]
        for s in referenced:
            lines += [f"### {s.label} vs paper: {s.paper}", ""]
            for team in teams:
                cs = [c for c in conds if c.team_size == team and s.reference(c)]
                lines += [f"{team}-vs-1:", ""] + _grid_table([s], cs, metrics, True, False) if cs else []
    if referenced:
        lines += [f"- {_agreement(s, conds, metrics)}" for s in referenced]
        lines += [
            "",
            "Paper columns: its Table I (2-vs-1) and Table II (PSTO at 2.0 m/s); Δ = ours − paper; `*`: "
            "the paper's SR lies outside our 95 % interval; `†`: our CT is more than "
            f"{100 * CT_TOLERANCE:.0f} % from the paper's; n/a: the paper has no such cell.",
            "",
        ]
    lines += ["## Outcomes", ""] + _outcomes(specs, conds, metrics)
    lines += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    path.write_text("\n".join(lines))


def write_outputs(
    out: Path,
    run: dict[str, Any],
    specs: Sequence[ControllerSpec],
    conds: Sequence[Condition],
    records: Sequence[EpisodeRecord],
) -> None:
    """results.csv, the plots and report.md from the episode records."""
    write_tables(out, run, specs, conds, summarize(specs, conds, records))


def write_tables(
    out: Path,
    run: dict[str, Any],
    specs: Sequence[ControllerSpec],
    conds: Sequence[Condition],
    metrics: Metrics,
) -> None:
    """results.csv, the plots and report.md from the metrics of every controller and condition."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "results.csv", metrics)
    plots = write_plots(out, specs, conds, metrics)
    if run.get("table"):
        plots += write_speed_plots(out, specs, conds, metrics)
    write_report(out / "report.md", run, specs, conds, metrics, plots)


# ---------------------------------------------------------------------------- episodes.jsonl, run.json
def version() -> str:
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


PROTOCOLS = {
    "onboard": "every controller on its own sensing (LiDAR, radio link, Kalman filters)",
    "paper": "heuristics on exact states and the true obstacle boxes (perception off); learned "
    "policies on their own sensing",
}
"""``--protocol`` settings of the evaluation and what they mean."""


def run_metadata(
    command: str,
    specs: Sequence[ControllerSpec],
    conds: Sequence[Condition],
    *,
    episodes: int,
    seed: int,
    overrides: dict[str, Any],
    compare: bool,
    workers: int | None,
    wall_s: float,
    n_records: int,
    backend: str = "local",
    protocol: str = "onboard",
    table: str | None = None,
) -> dict[str, Any]:
    """``run.json``: what the report needs besides the episodes (settings, timing, version)."""
    from psto_mj.tasks import make_config

    cfg = make_config(**overrides)
    return {
        "command": command,
        "controllers": [
            {"label": s.label, "source": s.source, "paper": s.paper}
            | ({"task_overrides": json.loads(s.task_overrides)} if s.task_overrides != "{}" else {})
            | ({"runtime": s.runtime} if s.runtime != "torch" else {})
            for s in specs
        ],
        "conditions": [dataclasses.astuple(c) for c in conds],
        "episodes": episodes,
        "seed": seed,
        "overrides": overrides,
        "compare": compare,
        "episode_steps": cfg.episode_steps,
        "control_dt": cfg.control_dt,
        "workers": workers,
        "backend": backend,
        "protocol": protocol,
        "wall_s": wall_s,
        "episodes_per_s": n_records / wall_s,
        "version": version(),
    } | ({"table": table} if table else {})


def write_run(out: Path, run: dict[str, Any], records: Sequence[EpisodeRecord] | None) -> None:
    """``episodes.jsonl`` (one compact JSON object per episode, in grid order) and ``run.json``;
    ``records`` ``None`` (a merged run, which has no episodes): ``run.json`` only."""
    if records is not None:
        with open(out / "episodes.jsonl", "w") as f:
            f.writelines(json.dumps(dataclasses.asdict(r), separators=(",", ":")) + "\n" for r in records)
    (out / "run.json").write_text(json.dumps(run, indent=1) + "\n")


def read_run(
    src: Path,
) -> tuple[dict[str, Any], list[ControllerSpec], list[Condition], list[EpisodeRecord]]:
    """What :func:`write_run` wrote to ``src``: the run, its controllers, conditions and episodes.

    Raises ``OSError``, ``ValueError``, ``TypeError`` or ``KeyError`` when ``src`` does not hold
    the files of a run.
    """
    run = json.loads((src / "run.json").read_text())
    lines = (src / "episodes.jsonl").read_text().splitlines()
    records = [EpisodeRecord(**json.loads(line)) for line in lines if line.strip()]
    return run, run_specs(run), run_conditions(run), records


def run_specs(run: dict[str, Any]) -> list[ControllerSpec]:
    """The controllers of a ``run.json``."""
    return [
        ControllerSpec(
            s["label"],
            s["source"],
            s["paper"],
            json.dumps(s.get("task_overrides", {})),
            s.get("runtime", "torch"),
        )
        for s in run["controllers"]
    ]


def run_conditions(run: dict[str, Any]) -> list[Condition]:
    """The conditions of a ``run.json``, in grid order."""
    return [Condition(*c) for c in run["conditions"]]
