"""How much of a controller's gap to the paper each switched-off cause closes, cell by cell.

``python -m psto_mj.evaluation.attribution BASE --arm NAME=DIR [--arm ...] [--threshold 15]
[--out FILE.md]``

``BASE`` and every arm are output directories of ``python -m psto_mj.evaluate`` over the same
grid and controllers (an arm may cover only some cells): the base with today's settings, each
arm with one suspected cause switched off (``--override perception=false`` for exact states and
the true obstacle boxes instead of LiDAR and the radio link, ``--override link.enabled=false``
for an ideal link, ...). For every cell where a controller's success rate is more than
``--threshold`` points from the paper's Table I, the table gives the gap and, per arm, the arm's
success rate and the share of the gap it closes: ``(arm - base) / (paper - base)`` -- 100 %
closes it, more overshoots, a negative share widens it.
Differences within the 95 % intervals of both runs are marked as not significant (``~``).
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from psto_mj.cli import fail
from psto_mj.evaluation.paper import paper_column, paper_value

Cell = tuple[str, float, int, int]  # controller, speed, obstacles, team size


@dataclass(frozen=True)
class Rate:
    """A cell's success rate and its 95 % interval, in percent."""

    sr: float
    low: float
    high: float

    def overlaps(self, other: Rate) -> bool:
        return self.low <= other.high and other.low <= self.high


def read_rates(directory: Path) -> dict[Cell, Rate]:
    """Success rates of ``directory/results.csv`` by (controller, speed, obstacles, team size); a
    heuristic with parameters (``apf@tuned``) counts as its controller (``apf``)."""
    path = directory / "results.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist (an output directory of python -m psto_mj.evaluate)")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    need = {"controller", "speed", "obstacles", "team_size", "success_rate", "sr_ci_low", "sr_ci_high"}
    if not rows or not need <= set(rows[0]):
        raise ValueError(
            f"{path} is not a results.csv of python -m psto_mj.evaluate (columns {sorted(need)})"
        )
    out: dict[Cell, Rate] = {}
    for r in rows:
        # A heuristic with other parameters (apf@tuned) is the same controller of the paper's.
        cell = (
            r["controller"].partition("@")[0],
            float(r["speed"]),
            int(r["obstacles"]),
            int(r["team_size"]),
        )
        if cell in out:
            raise ValueError(f"{path} has two rows for {cell[0]} at {cell[1]} m/s, {cell[2]} obstacles")
        out[cell] = Rate(*(100 * float(r[k]) for k in ("success_rate", "sr_ci_low", "sr_ci_high")))
    return out


@dataclass(frozen=True)
class GapRow:
    """One cell more than the threshold from the paper: base, paper, and each arm."""

    cell: Cell
    base: Rate
    paper: float
    arms: tuple[Rate | None, ...]

    @property
    def gap(self) -> float:
        return self.paper - self.base.sr

    def closed(self, k: int) -> float | None:
        """Share of the gap arm ``k`` closes (None where the arm lacks the cell)."""
        arm = self.arms[k]
        return None if arm is None else (arm.sr - self.base.sr) / self.gap


def gap_rows(
    base: dict[Cell, Rate], arms: Sequence[dict[Cell, Rate]], threshold: float = 15.0
) -> list[GapRow]:
    """Every cell of ``base`` whose success rate is more than ``threshold`` points from the paper's."""
    out = []
    for cell, rate in sorted(base.items()):
        controller, speed, obstacles, team = cell
        method = paper_column(controller)
        value = paper_value(method, speed, obstacles, team) if method else None
        if value is None or abs(value[0] - rate.sr) <= threshold:
            continue
        out.append(GapRow(cell, rate, value[0], tuple(a.get(cell) for a in arms)))
    return out


def table(rows: Sequence[GapRow], names: Sequence[str]) -> str:
    """The markdown table of :func:`gap_rows`, and a summary line per arm."""
    head = ["controller", "speed (m/s)", "obstacles", "SR here", "SR paper", "gap (pp)"]
    for name in names:
        head += [f"{name}: SR", f"{name}: gap closed"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        controller, speed, obstacles, _ = row.cell
        values = [controller, f"{speed:.1f}", str(obstacles), f"{row.base.sr:.1f}", f"{row.paper:.1f}"]
        values.append(f"{row.gap:+.1f}")
        for k, arm in enumerate(row.arms):
            if arm is None:
                values += ["-", "-"]
                continue
            mark = "~" if arm.overlaps(row.base) else ""
            values += [f"{arm.sr:.1f}", f"{mark}{100 * row.closed(k):.0f} %"]
        lines.append("| " + " | ".join(values) + " |")
    lines.append("")
    for k, name in enumerate(names):
        shares = [c for r in rows if (c := r.closed(k)) is not None]
        if not shares:
            continue
        better = sum(
            1 for r in rows if r.arms[k] is not None and r.closed(k) > 0 and not r.arms[k].overlaps(r.base)
        )
        lines.append(
            f"- **{name}**: closes a median {100 * sorted(shares)[len(shares) // 2]:.0f} % of the gap over "
            f"{len(shares)} cells; moves {better} of them towards the paper beyond both 95 % intervals."
        )
    return "\n".join(lines)


def _arm(text: str) -> tuple[str, Path]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"expected NAME=DIR, got {text!r}")
    return name, Path(path)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m psto_mj.evaluation.attribution",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("base", type=Path, help="evaluation output directory with today's settings")
    arm_help = "an evaluation of the same grid with one cause switched off (repeatable)"
    parser.add_argument("--arm", type=_arm, action="append", default=[], metavar="NAME=DIR", help=arm_help)
    parser.add_argument("--threshold", type=float, default=15.0, help="gap to the paper, pp (default 15)")
    parser.add_argument("--out", type=Path, help="write the table here (default: standard output)")
    args = parser.parse_args(argv)
    if not args.arm:
        fail(parser, "give at least one --arm NAME=DIR")
    try:
        base = read_rates(args.base)
        arms = [read_rates(d) for _, d in args.arm]
    except (FileNotFoundError, ValueError) as err:
        fail(parser, str(err))
    for (name, d), rates in zip(args.arm, arms):
        if not set(base) & set(rates):  # an arm may cover only the cells of interest, not none
            fail(parser, f"arm {name} ({d}) has no cell of the base {args.base} (another grid?)")
    text = table(gap_rows(base, arms, args.threshold), [n for n, _ in args.arm])
    if args.out:
        args.out.write_text(text + "\n")
    else:
        sys.stdout.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
