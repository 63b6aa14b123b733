"""Several evaluation runs as one table (``python -m psto_mj.evaluate --merge DIR,DIR``).

A grid of nine controllers over twenty cells is hours of episodes; runs made apart (other
days, other machines, one controller at a time) can be put side by side afterwards, because
an episode's seed depends only on its condition, its index and the base seed. What is merged
is each run's ``results.csv`` and ``run.json``: the runs must share the grid and every setting
that changes an episode (:data:`SHARED`), and their controller labels must differ.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from psto_mj.evaluation.grid import Condition, ControllerSpec, Metrics
from psto_mj.evaluation.report import read_csv, run_conditions, run_specs

SHARED = ("episodes", "seed", "overrides", "episode_steps", "control_dt", "protocol")
"""``run.json`` settings that merged runs must have in common (older runs have no ``protocol``:
they ran ``onboard``)."""


@dataclass(frozen=True)
class Merged:
    """The merged run: its ``run.json`` fields, controllers, conditions and metrics."""

    run: dict[str, Any]
    specs: list[ControllerSpec]
    conds: list[Condition]
    metrics: Metrics


def _read(src: Path) -> tuple[dict[str, Any], list[ControllerSpec], list[Condition], Metrics]:
    try:
        run = json.loads((src / "run.json").read_text())
        run.setdefault("protocol", "onboard")
        specs, conds, metrics = run_specs(run), run_conditions(run), read_csv(src / "results.csv")
    except (OSError, ValueError, TypeError, KeyError) as err:
        raise ValueError(f"{src} needs the run.json and results.csv of an evaluation run: {err}") from err
    missing = [(s.label, c) for s in specs for c in conds if (s.label, c) not in metrics]
    if missing:
        label, c = missing[0]
        raise ValueError(f"{src}/results.csv has no row for {label} at {c} ({len(missing)} missing)")
    return run, specs, conds, metrics


def merge_runs(srcs: Sequence[Path], order: Sequence[str] = ()) -> Merged:
    """The runs in ``srcs`` as one; ``order`` lists controller sources (names such as ``psto``)
    that must all be present and come first, in that order (a paper table's columns).

    Raises ``ValueError`` naming the run at fault when a run cannot be read, when the runs differ
    in a :data:`SHARED` setting or in their grid, when two runs have the same controller label,
    or when a controller of ``order`` is in none of them.
    """
    if not srcs:
        raise ValueError("give at least one run directory")
    parts = [(Path(src), *_read(Path(src))) for src in srcs]
    first, run0, _, conds0, _ = parts[0]
    specs: list[ControllerSpec] = []
    raw: dict[str, dict[str, Any]] = {}  # run.json's entry of each controller, by label
    metrics: Metrics = {}
    for src, run, run_specs_, conds, run_metrics in parts:
        for key in SHARED:
            if run[key] != run0[key]:
                ours, theirs = f"{key} = {run[key]!r}", f"{key} = {run0[key]!r}"
                raise ValueError(f"{src} has {ours}, {first} has {theirs}: not one grid")
        if set(conds) != set(conds0):
            extra = sorted(set(conds) ^ set(conds0), key=lambda c: (c.team_size, c.speed, c.obstacles))
            raise ValueError(f"{src} and {first} evaluate different conditions (e.g. {extra[0]})")
        for s in run_specs_:
            if s.label in {t.label for t in specs}:
                raise ValueError(f"{src}: controller {s.label!r} is in two of the runs; merge one of them")
            specs.append(s)
            raw[s.label] = next(r for r in run["controllers"] if r["label"] == s.label)
            metrics.update({(s.label, c): run_metrics[(s.label, c)] for c in conds0})
    sources = {s.source: s for s in specs}
    absent = [name for name in order if name not in sources]
    if absent:
        raise ValueError(
            f"no run has {', '.join(absent)}: evaluate them on the same grid "
            f"(python -m psto_mj.evaluate --controller {','.join(absent)} ... --out DIR) and add DIR"
        )
    ordered = [sources[name] for name in order]
    specs = ordered + [s for s in specs if s not in ordered]
    versions = list(dict.fromkeys(run["version"] for _, run, *_ in parts))
    wall = sum(run["wall_s"] for _, run, *_ in parts)
    episodes = sum(len(ss) for _, _, ss, _, _ in parts) * len(conds0) * run0["episodes"]
    workers = list(dict.fromkeys(run["workers"] for _, run, *_ in parts))
    merged = {key: run0[key] for key in SHARED} | {
        "controllers": [raw[s.label] for s in specs],
        "conditions": run0["conditions"],
        "compare": True,
        "workers": workers[0] if len(workers) == 1 else ", ".join(map(str, workers)),
        "backend": "ray" if any(run.get("backend") == "ray" for _, run, *_ in parts) else "local",
        "wall_s": wall,
        "episodes_per_s": episodes / wall if wall > 0 else float("nan"),
        "version": "; ".join(versions),
        "merged_from": [
            {"dir": str(src), "command": run["command"], "controllers": [s.label for s in ss]}
            for src, run, ss, _, _ in parts
        ],
    }
    return Merged(merged, specs, conds0, metrics)
