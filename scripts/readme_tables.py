"""Print the README's Table I comparisons from committed evaluation results (markdown on stdout).

    python scripts/readme_tables.py heuristics results/heuristics_2v1/results.csv
    python scripts/readme_tables.py policy results/psto_2v1/results.csv \
        --heuristics results/heuristics_2v1/results.csv

    python scripts/readme_tables.py ordering results/table1_2v1/results.csv
    python scripts/readme_tables.py targets teacher=results/teacher_2v1/results.csv \
        psto=results/psto_2v1/results.csv
    python scripts/readme_tables.py heuristics results/table1_2v1/results.csv \
        --controllers psto,separated,velocity,reactive,psto-1v1,open

``heuristics``: every controller's (or those of ``--controllers``) success rate here next to the
paper's Table I.
``policy``: the learned policy's success rate with its 95 % interval and capture time, the
paper's PSTO, and the best heuristic here in the same condition.
``ordering``: each method's mean success rate and capture time over the grid here and in the
paper and how its other episodes ended (collisions, timeouts, escapes), then the paper's claims
about their order (PSTO >= Separated-Input >= Velocity-Aware > Purely Reactive > 1-vs-1; PSTO
the fastest) counted cell by cell, here and in the paper.
``targets``: per cell, each LABEL=results.csv's success rate and capture time beside the paper's
PSTO and the learning targets (2-vs-1: >= 95 % at 0.8-1.0 m/s and >= 85 % at 1.2-1.6 m/s; 3- and
4-vs-1, Table II: >= 85 %), and how many cells each meets (capture time within 15 % of the paper's
counted apart).
"""

from __future__ import annotations

import argparse
import csv
import math
from collections import defaultdict
from pathlib import Path

from psto_mj.evaluation.grid import Condition
from psto_mj.evaluation.paper import (
    BASELINE_COLUMNS,
    CONTROLLER_COLUMNS,
    ct_matches,
    paper_column,
    paper_value,
)
from psto_mj.evaluation.report import read_csv
from psto_mj.policies import SOLO_NAME

_OURS = (*CONTROLLER_COLUMNS, *BASELINE_COLUMNS, SOLO_NAME)
COLUMNS = {c: paper_column(c, learned=c in BASELINE_COLUMNS) for c in _OURS}
"""Our controller names -> the paper's Table I columns (evaluation.paper's mapping)."""
CLAIMS = [
    ("psto", ">=", "separated"),
    ("separated", ">=", "velocity"),
    ("velocity", ">", "reactive"),
    ("reactive", ">", "psto-1v1"),
    ("psto", ">=", "open"),
]
"""The order of success rates the paper argues for, as (a, relation, b)."""


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        rows = [r for r in csv.DictReader(f) if r["team_size"] == "2"]
    if not rows:
        raise SystemExit(f"{path}: no 2-vs-1 rows")
    return rows


def cell(row: dict[str, str]) -> tuple[float, int]:
    return float(row["speed"]), int(row["obstacles"])


def paper_sr(method: str | None, speed: float, obstacles: int) -> str:
    value = paper_value(method, speed, obstacles, 2) if method else None
    return "-" if value is None else f"{value[0]:.1f}"


def heuristics_table(rows: list[dict[str, str]], only: list[str] | None = None) -> str:
    """Each controller's success rate here next to the paper's, cell by cell (``only``: these
    controllers, in this order)."""
    controllers = only or list(dict.fromkeys(r["controller"] for r in rows))
    by_cell: dict[tuple[float, int], dict[str, dict[str, str]]] = defaultdict(dict)
    for r in rows:
        by_cell[cell(r)][r["controller"]] = r
    head = ["speed (m/s)", "obstacles"] + [f"{c} SR {w}" for c in controllers for w in ("here", "paper")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (speed, obstacles), entries in sorted(by_cell.items()):
        values = [f"{speed:.1f}", str(obstacles)]
        for c in controllers:
            here = f"{100 * float(entries[c]['success_rate']):.1f}" if c in entries else "-"
            values += [here, paper_sr(COLUMNS.get(c) or paper_column(c), speed, obstacles)]
        lines.append("| " + " | ".join(values) + " |")
    return "\n".join(lines)


def policy_table(rows: list[dict[str, str]], heuristics: list[dict[str, str]], label: str = "policy") -> str:
    best: dict[tuple[float, int], dict[str, str]] = {}
    for r in heuristics:
        if cell(r) not in best or float(r["success_rate"]) > float(best[cell(r)]["success_rate"]):
            best[cell(r)] = r
    head = [
        "speed (m/s)",
        "obstacles",
        f"{label} SR % [95 % CI]",
        "CT (steps)",
        "paper PSTO SR",
        "paper PSTO CT",
        "best heuristic here",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in sorted(rows, key=cell):
        speed, obstacles = cell(r)
        paper = paper_value("PSTO", speed, obstacles, 2)
        h = best.get(cell(r))
        values = [
            f"{speed:.1f}",
            str(obstacles),
            f"{100 * float(r['success_rate']):.1f} "
            f"[{100 * float(r['sr_ci_low']):.1f}, {100 * float(r['sr_ci_high']):.1f}]",
            f"{float(r['capture_time_mean']):.1f}" if r["capture_time_mean"] else "-",
            "-" if paper is None else f"{paper[0]:.1f}",
            "-" if paper is None or paper[1] is None else f"{paper[1]:.1f}",
            "-" if h is None else f"{h['controller']} {100 * float(h['success_rate']):.1f}",
        ]
        lines.append("| " + " | ".join(values) + " |")
    return "\n".join(lines)


def _mean(values: list[float]) -> str:
    values = [v for v in values if v == v]  # nan: no capture in a cell
    return f"{sum(values) / len(values):.1f}" if values else "-"


def ordering_table(rows: list[dict[str, str]]) -> str:
    """Mean SR / CT per method, here and in the paper, and the paper's order claims cell by cell."""
    sr: dict[str, dict[tuple[float, int], float]] = defaultdict(dict)
    ct: dict[str, dict[tuple[float, int], float]] = defaultdict(dict)
    ends: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))  # how the others end
    for r in rows:
        sr[r["controller"]][cell(r)] = 100 * float(r["success_rate"])
        ct[r["controller"]][cell(r)] = float(r["capture_time_mean"] or "nan")
        for outcome in ("episodes", "collisions", "timeouts", "escapes"):
            ends[r["controller"]][outcome] += int(r[outcome])
    cells = sorted({cell(r) for r in rows})
    ours = [c for c in COLUMNS if c in sr]

    def paper(c: str, key: tuple[float, int], i: int) -> float:
        value = paper_value(COLUMNS[c], key[0], key[1], 2)
        return float("nan") if value is None or value[i] is None else value[i]

    head = ["method", "paper's column", "mean SR here", "mean SR paper", "mean CT here", "mean CT paper"]
    head += ["collisions / timeouts / escapes here"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in ours:
        values = [c, COLUMNS[c], _mean([sr[c][k] for k in cells]), _mean([paper(c, k, 0) for k in cells])]
        values += [_mean([ct[c][k] for k in cells]), _mean([paper(c, k, 1) for k in cells])]
        e = ends[c]
        values.append(f"{e['collisions']} / {e['timeouts']} / {e['escapes']} of {e['episodes']}")
        lines.append("| " + " | ".join(values) + " |")
    lines += ["", "| claim | cells where it holds here | in the paper |", "|---|---|---|"]
    holds = {">=": lambda a, b: a >= b - 1e-9, ">": lambda a, b: a > b}
    for a, rel, b in CLAIMS:
        if a in sr and b in sr:
            here = sum(holds[rel](sr[a][k], sr[b][k]) for k in cells)
            there = sum(holds[rel](paper(a, k, 0), paper(b, k, 0)) for k in cells)
            lines.append(f"| SR {a} {rel} {b} | {here} of {len(cells)} | {there} of {len(cells)} |")
    if "psto" in ct:
        rivals = [c for c in ours if c != "psto"]

        def fastest(times: dict[str, float]) -> bool:
            others = [times[c] for c in rivals if times[c] == times[c]]
            return times["psto"] == times["psto"] and all(times["psto"] <= t for t in others)

        here = sum(fastest({c: ct[c][k] for c in ours}) for k in cells)
        there = sum(fastest({c: paper(c, k, 1) for c in ours}) for k in cells)
        lines.append(f"| CT psto the lowest of all | {here} of {len(cells)} | {there} of {len(cells)} |")
    return "\n".join(lines)


def target_sr(cond: Condition) -> float:
    """The learning target for a cell, in % (2-vs-1: 95 up to 1.0 m/s, 85 above; larger teams 85)."""
    return 95.0 if cond.team_size == 2 and cond.speed <= 1.0 else 85.0


def targets_table(runs: list[tuple[str, Path]]) -> str:
    """Each run's SR and CT per cell, the paper's PSTO and the target; then the cells met."""
    metrics = {label: {c: m for (_, c), m in read_csv(path).items()} for label, path in runs}
    cells = sorted(
        {c for per in metrics.values() for c in per}, key=lambda c: (c.team_size, c.speed, c.obstacles)
    )
    head = ["speed (m/s)", "obstacles", "team"]
    head += [f"{label} {k}" for label, _ in runs for k in ("SR %", "CT")]
    head += ["paper PSTO SR", "paper PSTO CT", "target SR"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    met = {label: [0, 0, 0] for label, _ in runs}  # SR met, CT within 15 %, cells
    for c in cells:
        paper = paper_value("PSTO", c.speed, c.obstacles, c.team_size)
        values = [f"{c.speed:.1f}", str(c.obstacles), f"{c.team_size}v1"]
        for label, _ in runs:
            m = metrics[label].get(c)
            if m is None:
                values += ["-", "-"]
                continue
            sr, ct = 100 * m.success_rate, m.capture_time_mean
            values += [f"{sr:.1f}", "-" if math.isnan(ct) else f"{ct:.1f}"]
            met[label][0] += sr >= target_sr(c)
            met[label][1] += paper is not None and ct_matches(ct, paper[1])
            met[label][2] += 1
        values += (
            ["-", "-"]
            if paper is None
            else [f"{paper[0]:.1f}", "-" if paper[1] is None else f"{paper[1]:.1f}"]
        )
        values.append(f">= {target_sr(c):.0f}")
        lines.append("| " + " | ".join(values) + " |")
    lines.append("")
    for label, (sr_ok, ct_ok, total) in met.items():
        lines.append(
            f"- {label}: SR target met in {sr_ok} of {total} cells, CT within 15 % of the paper's in {ct_ok}"
        )
    return "\n".join(lines)


def _run(text: str) -> tuple[str, Path]:
    label, sep, path = text.partition("=")
    if not sep or not label:
        raise argparse.ArgumentTypeError(f"expected LABEL=results.csv, got {text!r}")
    return label, Path(path)


def main() -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=fmt)
    parser.add_argument("table", choices=("heuristics", "policy", "ordering", "targets"))
    parser.add_argument(
        "results", help="results.csv of python -m psto_mj.evaluate (targets: LABEL=results.csv ...)"
    )
    parser.add_argument("more", nargs="*", help="targets: further LABEL=results.csv")
    parser.add_argument("--heuristics", type=Path, help="the heuristics' results.csv (policy table)")
    parser.add_argument("--label", default="policy", help="the policy's name in the header (policy table)")
    parser.add_argument("--controllers", help="a,b,...: these controllers, in this order (heuristics table)")
    args = parser.parse_args()
    if args.table == "targets":
        try:
            print(targets_table([_run(t) for t in (args.results, *args.more)]))
        except (argparse.ArgumentTypeError, OSError, ValueError) as err:
            parser.error(str(err))
        return
    if args.more:
        parser.error(f"{args.table} takes one results.csv")
    rows = read_rows(Path(args.results))
    if args.table == "heuristics":
        only = args.controllers.split(",") if args.controllers else None
        missing = sorted(set(only or []) - {r["controller"] for r in rows})
        if missing:
            parser.error(f"{args.results} has no rows for {', '.join(missing)}")
        print(heuristics_table(rows, only))
    elif args.table == "ordering":
        print(ordering_table(rows))
    else:
        if args.heuristics is None:
            parser.error("the policy table needs --heuristics results/heuristics_2v1/results.csv")
        print(policy_table(rows, read_rows(args.heuristics), args.label))


if __name__ == "__main__":
    main()
