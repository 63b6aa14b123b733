"""Learning by the hour: ``python -m psto_mj.hours --help``.

Evaluates the checkpoints of one or more training lineages on a fixed selection set (episodes
seeded apart from the evaluation's, by default ``--seed 1``) and plots capture rate, and the
capture time of the captures beside the paper's, against the wall-clock hours each checkpoint
cost on the machine that trained it. A checkpoint's own
``wall_time`` counts its run from the start (resumed runs carry it on); ``--after`` adds what a
lineage was built on (a distilled student: its teacher and the policy it started from).

    python -m psto_mj.hours --out docs/hours \\
        --lineage "PPO end to end=runs/default/model_150.pt,checkpoints/value_noclip/model_325.pt" \\
        --lineage "teacher=checkpoints/teacher/model_375.pt,checkpoints/teacher_c40/model_450.pt" \\
        --lineage "student=runs/student" \\
        --after "student=checkpoints/teacher_c40/model_450.pt+checkpoints/value_noclip/model_325.pt"

Writes ``hours.csv`` (a row per checkpoint and condition) and ``hours.png``. Re-running with the
same ``--out`` evaluates only checkpoints not in ``hours.csv`` yet (same selection settings).
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from psto_mj.cli import fail
from psto_mj.evaluation.paper import CT_TOLERANCE, paper_value
from psto_mj.policies.compat import PolicyLoadError
from psto_mj.policies.policy_files import read_checkpoint

COLUMNS = (
    "lineage",
    "checkpoint",
    "iteration",
    "samples",
    "hours",
    "speed",
    "obstacles",
    "team_size",
    "episodes",
    "seed",
    "success_rate",
    "sr_ci_low",
    "sr_ci_high",
    "capture_time_mean",
)


def run_checkpoints(path: Path) -> list[Path]:
    """A run directory's ``model_<N>.pt`` in iteration order, or ``path`` itself."""
    if not path.is_dir():
        return [path]
    found = sorted(path.glob("model_*.pt"), key=lambda p: int(re.sub(r"\D", "", p.stem) or 0))
    if not found:
        raise PolicyLoadError(f"{path} holds no model_<N>.pt checkpoints")
    return found


def wall_hours(path: Path) -> tuple[float, int, int]:
    """(hours of training, iteration, agent-steps) a checkpoint records (``PATH+full``: ``PATH``'s)."""
    from psto_mj.policies import split_speed_suffix

    path = Path(split_speed_suffix(str(path))[0])
    data = read_checkpoint(path, ("actor_cfg", "actor_state_dict"), "training checkpoint")
    if data.get("wall_time") is None:
        raise PolicyLoadError(f"{path} records no wall_time (a slim policy?); give its training checkpoint")
    return float(data["wall_time"]) / 3600.0, int(data.get("iteration", 0)), int(data.get("samples", 0))


def parse_lineages(items: Sequence[str], flag: str) -> dict[str, list[str]]:
    """``["NAME=A,B", ...]`` as {NAME: [A, B]} (``--after`` separates its files with ``+``)."""
    out: dict[str, list[str]] = {}
    for item in items:
        name, sep, value = item.partition("=")
        sep_files = "+" if flag == "--after" else ","
        files = [v.strip() for v in value.split(sep_files) if v.strip()]
        if not sep or not name.strip() or not files:
            raise ValueError(f"{flag} takes NAME=PATH{sep_files}PATH..., got {item!r}")
        out[name.strip()] = files
    return out


def evaluate_checkpoint(
    path: Path, speeds: str, obstacles: str, episodes: int, seed: int, workers: int | None
) -> list[dict[str, str]]:
    """The evaluation's results.csv rows for one checkpoint on the selection set."""
    from psto_mj import evaluate

    with tempfile.TemporaryDirectory() as tmp:
        argv = ["--controller", str(path), "--speeds", speeds, "--obstacles", obstacles]
        argv += ["--team-sizes", "2", "--episodes", str(episodes), "--seed", str(seed)]
        argv += ["--out", tmp, "--no-episodes", "--quiet"]
        if workers is not None:
            argv += ["--workers", str(workers)]
        evaluate.main(argv)
        with open(Path(tmp) / "results.csv", newline="") as f:
            return list(csv.DictReader(f))


def read_rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_hours(rows: Sequence[dict[str, str]], out: Path) -> Path:
    """Training hours against capture rate (95 % CI bars, top row) and capture time (bottom row),
    each beside the paper's PSTO figure (the capture time with the band within
    :data:`~psto_mj.evaluation.paper.CT_TOLERANCE` of it): a column per condition, a line per lineage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conds = sorted({(float(r["speed"]), int(r["obstacles"])) for r in rows})
    lineages = list(dict.fromkeys(r["lineage"] for r in rows))
    fig, axes = plt.subplots(
        2, len(conds), figsize=(4.6 * len(conds), 6.6), squeeze=False, sharey="row", sharex="col"
    )
    for col, (speed, obst) in enumerate(conds):
        rate_ax, time_ax = axes[0][col], axes[1][col]
        for i, name in enumerate(lineages):
            sel = [
                r
                for r in rows
                if r["lineage"] == name and float(r["speed"]) == speed and int(r["obstacles"]) == obst
            ]
            sel.sort(key=lambda r: float(r["hours"]))
            x = np.array([float(r["hours"]) for r in sel])
            y = 100 * np.array([float(r["success_rate"]) for r in sel])
            lo = 100 * np.array([float(r["sr_ci_low"]) for r in sel])
            hi = 100 * np.array([float(r["sr_ci_high"]) for r in sel])
            # A blank capture time: no capture in that cell (results.csv writes nan so).
            ct = np.array([float(r["capture_time_mean"] or "nan") for r in sel])
            # Past ten lineages the colours repeat: the markers and lines tell them apart.
            style = {"color": f"C{i % 10}", "marker": "os^"[i // 10 % 3], "ls": ("-", "--", ":")[i // 10 % 3]}
            rate_ax.errorbar(x, y, yerr=[y - lo, hi - y], ms=4, capsize=2, label=name, **style)
            time_ax.plot(x, ct, ms=4, **style)
        paper = paper_value("PSTO", speed, obst, 2)
        if paper is not None:
            rate_ax.axhline(paper[0], color="k", lw=1, ls="--")  # named in the capture-time legend
        if paper is not None and paper[1] is not None:
            time_ax.axhline(paper[1], color="k", lw=1, ls="--", label="the paper's PSTO")
            band = ((1 - CT_TOLERANCE) * paper[1], (1 + CT_TOLERANCE) * paper[1])
            time_ax.axhspan(*band, color="k", alpha=0.08, label=f"within {100 * CT_TOLERANCE:.0f} % of it")
            time_ax.legend(loc="upper right", fontsize=7)
        rate_ax.set_title(f"evader {speed:g} m/s, {obst} obstacles (2 vs 1)")
        rate_ax.set_ylim(0, 102)
        time_ax.set_xlabel("training wall-clock (h, this machine)")
        for ax in (rate_ax, time_ax):
            ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("capture rate on the selection set (%)")
    axes[1][0].set_ylabel("capture time of the captures (steps)")
    # Below the panels, not inside one: any corner of a panel hides some lineage's points.
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.tight_layout()
    legend = fig.legend(
        handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=min(3, len(labels)), fontsize=8
    )
    path = out / "hours.png"
    fig.savefig(path, dpi=120, bbox_extra_artists=(legend,), bbox_inches="tight")
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m psto_mj.hours",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--lineage",
        action="append",
        default=[],
        metavar="NAME=PATH,...",
        help="a lineage's checkpoints or run directories, oldest first (repeatable)",
    )
    parser.add_argument(
        "--after",
        action="append",
        default=[],
        metavar="NAME=PATH+...",
        help="the lineage NAME started from these checkpoints: their hours are added to its own",
    )
    parser.add_argument("--out", required=True, help="output directory (hours.csv, hours.png)")
    parser.add_argument("--speeds", default="1.0,1.4", help="selection speeds (default: 1.0,1.4)")
    parser.add_argument("--obstacles", default="3", help="selection obstacle counts (default: 3)")
    parser.add_argument("--episodes", type=int, default=40, help="episodes per condition (default: 40)")
    parser.add_argument(
        "--seed", type=int, default=1, help="selection seed, not the evaluation's (default: 1)"
    )
    parser.add_argument("--workers", type=int, default=None, help="evaluation workers (default: cores)")
    args = parser.parse_args(argv)
    try:
        lineages = parse_lineages(args.lineage, "--lineage")
        after = parse_lineages(args.after, "--after")
        unknown = sorted(set(after) - set(lineages))
        if not lineages or unknown:
            raise ValueError(
                f"--after names lineages not given by --lineage: {', '.join(unknown)}"
                if unknown
                else "give at least one --lineage NAME=PATH,..."
            )
        offset = {name: sum(wall_hours(Path(p))[0] for p in files) for name, files in after.items()}
        plan = [
            (name, ck) for name, paths in lineages.items() for p in paths for ck in run_checkpoints(Path(p))
        ]
        info = {ck: wall_hours(ck) for _, ck in plan}
    except (ValueError, PolicyLoadError) as err:
        fail(parser, str(err))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = out / "hours.csv"
    rows = read_rows(table)
    done = {(r["lineage"], r["checkpoint"], r["episodes"], r["seed"]) for r in rows}
    todo = [(n, ck) for n, ck in plan if (n, str(ck), str(args.episodes), str(args.seed)) not in done]
    for i, (name, ck) in enumerate(todo, 1):
        hours, iteration, samples = info[ck]
        hours += offset.get(name, 0.0)
        print(f"[{i}/{len(todo)}] {name}: {ck} ({hours:.2f} h)", file=sys.stderr)
        for r in evaluate_checkpoint(ck, args.speeds, args.obstacles, args.episodes, args.seed, args.workers):
            rows.append(
                {
                    "lineage": name,
                    "checkpoint": str(ck),
                    "iteration": str(iteration),
                    "samples": str(samples),
                    "hours": f"{hours:.4f}",
                    **{k: r[k] for k in ("speed", "obstacles", "team_size", "episodes")},
                    "seed": str(args.seed),
                    **{k: r[k] for k in ("success_rate", "sr_ci_low", "sr_ci_high", "capture_time_mean")},
                }
            )
        with open(table, "w", newline="") as f:  # after every checkpoint: an interrupted run keeps its work
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    keep = [r for r in rows if r["episodes"] == str(args.episodes) and r["seed"] == str(args.seed)]
    if not keep:
        fail(parser, f"no results in {table} for --episodes {args.episodes} --seed {args.seed}")
    print(f"{plot_hours(keep, out)} ({len(keep)} rows in {table})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
