"""Tune heuristics' parameters at one speed, as the paper's baselines were ("optimized at 0.8 m/s").

``python -m psto_mj.evaluation.tune apf,angelani,janosov [--speed 0.8] [--obstacles 0,3,6,9]
[--episodes 40] [--trials 12] [--seed 1] [--search-seed 0] [--workers N] [--override KEY=VALUE]
--out FILE.json``

Random search. Trial 0 of each heuristic is its defaults; every other trial draws each parameter
of :data:`SPACE` log-uniformly within [x/2, 2x] of its default x (Janosov's friction sign both
ways). All trials play the same episodes of every obstacle count at ``--speed`` with the selection
seed ``--seed`` (the evaluation's tables use seed 0: tuning on them would select on the test
set); a trial's score is its mean success rate over the obstacle counts, ties going to the lower
mean capture time. ``FILE.json`` keeps each heuristic's best parameters (what ``--controller
NAME@FILE.json`` reads; ``NAME@tuned`` reads the shipped ``psto_mj/data/heuristics_tuned.json``)
with the command and the selection scores; ``FILE.csv`` has every trial.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from psto_mj.cli import add_override_flag, fail, parse_assignments
from psto_mj.evaluation.grid import Condition, ControllerSpec, Metrics, run_grid, summarize
from psto_mj.policies.heuristics import PARAMS, TUNED_FORMAT, flat_params, params_from_flat

SPACE: dict[str, tuple[str, ...]] = {
    "apf": ("spacing_radius", "spacing_offset", "spacing_lambda", "repulsion.rho0", "repulsion.rho_unit"),
    "angelani": ("r_rep", "r0", "sigma", "repulsion.rho0", "repulsion.rho_unit"),
    "janosov": (
        "tau_max",
        "c_v",
        "c_inter",
        "r_inter",
        "c_f",
        "wall_start",
        "wall_width",
        "repulsion.rho0",
        "repulsion.rho_unit",
    ),
    "pincer": ("horizon", "reach", "wall_offset", "min_speed", "spacing", "spacing_gain", "repulsion_gain"),
}
"""The parameters each heuristic's search varies (the rest keep their defaults)."""


def draw_trials(name: str, trials: int, rng: np.random.Generator) -> list[dict[str, float]]:
    """``trials`` parameter sets of heuristic ``name``: its defaults first, then random draws."""
    default = flat_params(PARAMS[name]())
    out = [dict(default)]
    for _ in range(trials - 1):
        values = dict(default)
        for key in SPACE[name]:
            values[key] = round(default[key] * float(np.exp(rng.uniform(-math.log(2), math.log(2)))), 4)
        if "damping_sign" in values:
            values["damping_sign"] = float(rng.choice([1.0, -1.0]))
        params_from_flat(name, values)  # every draw is a valid parameter set
        out.append(values)
    return out


@dataclasses.dataclass(frozen=True)
class Trial:
    """One parameter set of one heuristic and how it did on the selection episodes."""

    controller: str
    index: int
    params: dict[str, float]
    success_rate: float
    """Mean over the obstacle counts, in [0, 1]."""
    capture_time: float
    """Mean over the obstacle counts of the mean capture time, steps (nan without captures)."""

    def key(self) -> tuple[float, float]:
        ct = self.capture_time if math.isfinite(self.capture_time) else math.inf
        return (-self.success_rate, ct)


def score(
    specs: Sequence[ControllerSpec], conditions: Sequence[Condition], metrics: Metrics
) -> list[tuple[float, float]]:
    """Per spec: (mean success rate, mean capture time) over ``conditions``."""
    out = []
    for spec in specs:
        cells = [metrics[(spec.label, c)] for c in conditions]
        cts = [m.capture_time_mean for m in cells if m.captures]
        out.append(
            (float(np.mean([m.success_rate for m in cells])), float(np.mean(cts)) if cts else math.nan)
        )
    return out


def tune(
    names: Sequence[str],
    conditions: Sequence[Condition],
    episodes: int,
    trials: int,
    seed: int,
    search_seed: int,
    workers: int,
    progress: bool = False,
    overrides: dict | None = None,
) -> dict[str, list[Trial]]:
    """Every heuristic's trials, best first, from one grid run over all of them (in worlds with
    the TaskConfig ``overrides``, e.g. those a policy is cloned in)."""
    rng = np.random.default_rng(search_seed)
    drawn = [(name, k, values) for name in names for k, values in enumerate(draw_trials(name, trials, rng))]
    specs = [
        ControllerSpec(f"{name}#{k}", f"{name}@{json.dumps(values, sort_keys=True)}")
        for name, k, values in drawn
    ]
    records = run_grid(
        specs, conditions, episodes, base_seed=seed, workers=workers, overrides=overrides, progress=progress
    )
    scores = score(specs, conditions, summarize(specs, conditions, records))
    out: dict[str, list[Trial]] = {name: [] for name in names}
    for (name, k, values), (sr, ct) in zip(drawn, scores, strict=True):
        out[name].append(Trial(name, k, values, sr, ct))
    return {name: sorted(ts, key=Trial.key) for name, ts in out.items()}


def write(path: Path, results: dict[str, list[Trial]], meta: dict) -> None:
    """The best parameters per heuristic to ``path`` (JSON) and every trial to its .csv sibling."""
    best = {
        name: {
            "params": ts[0].params,
            "trial": ts[0].index,
            "selection_success_rate": round(ts[0].success_rate, 6),
            "selection_capture_time": round(ts[0].capture_time, 3),
            "defaults_success_rate": round(next(t for t in ts if t.index == 0).success_rate, 6),
        }
        for name, ts in results.items()
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"format": TUNED_FORMAT, **meta, "controllers": best}, indent=1) + "\n")
    keys = sorted({k for ts in results.values() for t in ts for k in t.params})
    with path.with_suffix(".csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["controller", "trial", "success_rate", "capture_time", *keys])
        for name, ts in results.items():
            for t in sorted(ts, key=lambda t: t.index):
                w.writerow(
                    [name, t.index, f"{t.success_rate:.6f}", f"{t.capture_time:.3f}"]
                    + [t.params.get(k, "") for k in keys]
                )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m psto_mj.evaluation.tune",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("controllers", help=f"comma list of heuristics: {', '.join(sorted(PARAMS))}")
    parser.add_argument(
        "--speed", type=float, default=0.8, help="evader speed, m/s (default 0.8, the paper's)"
    )
    parser.add_argument("--obstacles", default="0,3,6,9", help="obstacle counts (default 0,3,6,9)")
    parser.add_argument("--team-size", type=int, default=2, help="pursuers (default 2)")
    parser.add_argument("--episodes", type=int, default=40, help="episodes per trial and obstacle count (40)")
    parser.add_argument(
        "--trials", type=int, default=12, help="parameter sets per heuristic, defaults included (12)"
    )
    parser.add_argument("--seed", type=int, default=1, help="episode seed (default 1; the evaluation uses 0)")
    parser.add_argument("--search-seed", type=int, default=0, help="seed of the random search (default 0)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    parser.add_argument(
        "--out", type=Path, required=True, help="parameter file to write (JSON; .csv beside it)"
    )
    add_override_flag(
        parser, "TaskConfig field of the trials' worlds, as in python -m psto_mj.evaluate (repeatable)"
    )
    args = parser.parse_args(argv)

    from psto_mj.tasks import make_config

    names = [n.strip().lower() for n in args.controllers.split(",") if n.strip()]
    unknown = [n for n in names if n not in PARAMS]
    if not names or unknown:
        fail(
            parser,
            f"controllers: {', '.join(unknown) or 'none given'}; choose from {', '.join(sorted(PARAMS))}",
        )
    for flag, value, lo in (("--episodes", args.episodes, 1), ("--trials", args.trials, 1)):
        if value < lo:
            fail(parser, f"{flag} must be >= {lo}, got {value}")
    try:
        overrides = parse_assignments(args.override, "--override")
    except ValueError as e:
        fail(parser, f"{e} (e.g. perception=false)")
    try:
        counts = [int(x) for x in args.obstacles.split(",")]
        conditions = [Condition(args.speed, n, args.team_size) for n in counts]
        for c in conditions:
            make_config(c.team_size, c.obstacles, c.speed, **overrides)
    except ValueError as e:
        fail(parser, f"--speed / --obstacles / --team-size / --override: {e}")
    workers = args.workers or len(os.sched_getaffinity(0))
    t0 = time.perf_counter()
    results = tune(
        names, conditions, args.episodes, args.trials, args.seed, args.search_seed, workers, True, overrides
    )
    meta = {
        "command": "python -m psto_mj.evaluation.tune " + " ".join(sys.argv[1:] if argv is None else argv),
        "speed": args.speed,
        "obstacles": counts,
        "team_size": args.team_size,
        "episodes": args.episodes,
        "trials": args.trials,
        "seed": args.seed,
        "search_seed": args.search_seed,
        "overrides": overrides,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    write(args.out, results, meta)
    for name, ts in results.items():
        default = next(t for t in ts if t.index == 0)
        best = ts[0]
        print(
            f"{name}: trial {best.index} {100 * best.success_rate:.1f} % "
            f"(defaults {100 * default.success_rate:.1f} %), capture time {best.capture_time:.1f} steps"
        )
    print(f"wrote {args.out} and {args.out.with_suffix('.csv')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
