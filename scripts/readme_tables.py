"""Print the README's Table I comparisons from committed evaluation results (markdown on stdout).

    python scripts/readme_tables.py heuristics results/heuristics_2v1/results.csv
    python scripts/readme_tables.py policy results/psto_2v1/results.csv \
        --heuristics results/heuristics_2v1/results.csv

``heuristics``: every heuristic's success rate here next to the paper's Table I.
``policy``: the learned policy's success rate with its 95 % interval and capture time, the
paper's PSTO, and the best heuristic here in the same condition.
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

from psto_mj.evaluation.paper import paper_column, paper_value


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


def heuristics_table(rows: list[dict[str, str]]) -> str:
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    by_cell: dict[tuple[float, int], dict[str, dict[str, str]]] = defaultdict(dict)
    for r in rows:
        by_cell[cell(r)][r["controller"]] = r
    head = ["speed (m/s)", "obstacles"] + [f"{c} SR {w}" for c in controllers for w in ("here", "paper")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (speed, obstacles), entries in sorted(by_cell.items()):
        values = [f"{speed:.1f}", str(obstacles)]
        for c in controllers:
            here = f"{100 * float(entries[c]['success_rate']):.1f}" if c in entries else "-"
            values += [here, paper_sr(paper_column(c), speed, obstacles)]
        lines.append("| " + " | ".join(values) + " |")
    return "\n".join(lines)


def policy_table(rows: list[dict[str, str]], heuristics: list[dict[str, str]]) -> str:
    best: dict[tuple[float, int], dict[str, str]] = {}
    for r in heuristics:
        if cell(r) not in best or float(r["success_rate"]) > float(best[cell(r)]["success_rate"]):
            best[cell(r)] = r
    head = [
        "speed (m/s)",
        "obstacles",
        "shipped policy SR % [95 % CI]",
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


def main() -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=fmt)
    parser.add_argument("table", choices=("heuristics", "policy"))
    parser.add_argument("results", type=Path, help="results.csv of python -m psto_mj.evaluate")
    parser.add_argument("--heuristics", type=Path, help="the heuristics' results.csv (policy table)")
    args = parser.parse_args()
    rows = read_rows(args.results)
    if args.table == "heuristics":
        print(heuristics_table(rows))
    else:
        if args.heuristics is None:
            parser.error("the policy table needs --heuristics results/heuristics_2v1/results.csv")
        print(policy_table(rows, read_rows(args.heuristics)))


if __name__ == "__main__":
    main()
