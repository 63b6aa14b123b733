"""Draw the end-to-end PPO policy's whole training history as one learning curve (docs/learning_curve.png).

    python scripts/lineage_curve.py --out docs/learning_curve.png

The PPO policy shipped until 0.2.0 continues three committed runs (docs/results_log.md, "The end-to-end
PPO policy"):
``checkpoints/default`` up to iteration 150, ``checkpoints/finetune_r14`` (the 1.4 m capture
radius) up to 175, and ``checkpoints/value_noclip`` (value clipping off, fixed learning rate
1e-4) from there; this joins their progress.csv rows at those iterations.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from psto_mj.training.progress import plot_progress

ROOT = Path(__file__).resolve().parents[1]
LINEAGE = (  # run directory, first iteration taken from it
    ("checkpoints/default", 0),
    ("checkpoints/finetune_r14", 150),
    ("checkpoints/value_noclip", 175),
)
EVENTS = {150: "radius 1.4 m", 175: "value clipping off", 325: "shipped (325)"}


def joined_rows() -> list[dict[str, str]]:
    rows: list[dict[str, str]] = []
    for i, (run, start) in enumerate(LINEAGE):
        end = LINEAGE[i + 1][1] if i + 1 < len(LINEAGE) else None
        with open(ROOT / run / "progress.csv") as f:
            part = [r for r in csv.DictReader(f) if int(r["iteration"]) >= start]
        rows += [r for r in part if end is None or int(r["iteration"]) < end]
    return rows


def main() -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=fmt)
    parser.add_argument("--out", type=Path, default=ROOT / "docs/learning_curve.png")
    args = parser.parse_args()
    rows = joined_rows()
    plot_progress(rows, args.out, EVENTS, title="Shipped policy's training")
    print(f"{args.out}: {len(rows)} iterations, {rows[-1]['samples']} agent-steps")


if __name__ == "__main__":
    main()
