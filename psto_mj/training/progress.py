"""A run's progress: ``progress.csv`` (one row per PPO iteration) and its learning-curve plot."""

from __future__ import annotations

import csv
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TextIO

import numpy as np

PROGRESS_FIELDS = [
    "iteration",
    "samples",
    "wall_time",
    "stage",
    "episodes",
    "success_rate",
    "collision_rate",
    "curriculum_success_rate",
    "mean_return",
    "collect_s",
    "learn_s",
    "samples_per_s",
    "value_loss",
    "entropy",
    "learning_rate",
    "behavior_loss",
]


class ProgressLog:
    """``progress.csv`` of a run directory, open for appending rows.

    Rows of iterations from ``first_iteration`` on (left by a run killed between a row and its
    checkpoint) are dropped when it opens, so each iteration appears once after a resume.
    """

    def __init__(self, run_dir: Path, first_iteration: int) -> None:
        path = run_dir / "progress.csv"
        rows = []
        if path.exists():
            with open(path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) < first_iteration]
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=PROGRESS_FIELDS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
        tmp.replace(path)
        self._file: TextIO = open(path, "a", newline="")  # noqa: SIM115 (open for the whole run)
        self._writer = csv.DictWriter(self._file, fieldnames=PROGRESS_FIELDS)

    def write(self, row: dict[str, Any]) -> None:
        """Append ``row`` and flush it (a killed run keeps every row written)."""
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def progress_row(
    *,
    iteration: int,
    samples: int,
    wall_time: float,
    stage: int,
    curriculum_success_rate: float,
    outcomes: list[str],
    returns: Iterable[float],
    collect: float,
    learn: float,
    rollout_samples: int,
    loss: dict[str, float],
    learning_rate: float,
    stats: dict[str, float] | None = None,
) -> dict[str, Any]:
    """One progress.csv row: ``outcomes`` of the episodes that ended in this iteration, ``returns``
    of the last episodes (the moving average), ``collect``/``learn`` seconds; ``loss`` and
    ``stats`` as rsl-rl's update returned them."""
    stats = stats or {}
    n = len(outcomes)
    returns = list(returns)
    return {
        "iteration": iteration,
        "samples": samples,
        "wall_time": round(wall_time, 2),
        "stage": stage,
        "episodes": n,
        "success_rate": outcomes.count("capture") / n if n else float("nan"),
        "collision_rate": outcomes.count("collision") / n if n else float("nan"),
        "curriculum_success_rate": round(curriculum_success_rate, 4),
        "mean_return": float(np.mean(returns)) if returns else float("nan"),
        "collect_s": round(collect, 3),
        "learn_s": round(learn, 3),
        "samples_per_s": rollout_samples / max(collect + learn, 1e-9),
        # PPO's value loss; SAC's critic loss (its Q ensemble's, categorical by default).
        "value_loss": loss.get("value", loss.get("critic", float("nan"))),
        # rsl-rl 6's PPO reports the entropy *loss* (-entropy), its SAC the sampled entropy as a
        # statistic; the column keeps the entropy itself.
        "entropy": -loss["entropy"]
        if "entropy" in loss
        else stats.get("Model/mean_policy_entropy", float("nan")),
        # Distillation: mean squared student-teacher action error of the update (m/s)^2.
        "behavior_loss": loss.get("behavior", float("nan")),
        "learning_rate": learning_rate,
    }


def plot_learning_curve(run_dir: Path) -> Path | None:
    """``run_dir``/learning_curve.png from its progress.csv (see :func:`plot_progress`)."""
    path = run_dir / "progress.csv"
    if not path.exists():
        return None
    with open(path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return None
    return plot_progress(rows, run_dir / "learning_curve.png")


def plot_progress(
    rows: list[dict[str, str]],
    out: Path,
    events: dict[int, str] | None = None,
    title: str = "PSTO training",
) -> Path:
    """Success rate and return against samples from progress.csv rows, curriculum stages shaded.

    ``events`` maps iterations to labels drawn as vertical lines (e.g. the shipped checkpoint).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.array([float(r["samples"]) for r in rows]) / 1e6
    sr = np.array([float(r["success_rate"]) for r in rows])
    ret = np.array([float(r["mean_return"]) for r in rows])
    stage = np.array([int(r["stage"]) for r in rows])

    def smooth(v: np.ndarray, k: int = 10) -> np.ndarray:
        # Iterations without a finished episode (NaN) are skipped, not counted as zero.
        if len(v) < k:
            return v
        ok = np.isfinite(v)
        total = np.convolve(np.where(ok, v, 0.0), np.ones(k), mode="same")
        count = np.convolve(ok.astype(float), np.ones(k), mode="same")
        return np.divide(total, count, out=np.full_like(total, np.nan), where=count > 0)

    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a.plot(x, sr, ".", alpha=0.25, color="tab:blue")
    a.plot(x, smooth(sr), color="tab:blue", label="capture rate (training episodes)")
    a.set_ylabel("success rate")
    a.set_ylim(0, 1)
    b.plot(x, ret, color="tab:green")
    b.set_ylabel("mean episode return")
    b.set_xlabel("agent-steps (millions)")
    for ax in (a, b):
        for s in np.unique(stage):
            xs = x[stage == s]
            ax.axvspan(xs.min(), xs.max(), color=f"C{s % 10}", alpha=0.06)
    iterations = np.array([int(r["iteration"]) for r in rows])
    for it, label in (events or {}).items():
        at = x[np.searchsorted(iterations, it).clip(0, len(x) - 1)]
        for ax in (a, b):
            ax.axvline(at, color="0.3", linestyle="--", linewidth=0.8)
        a.annotate(label, (at, 0.98), rotation=90, fontsize=7, ha="right", va="top")
    a.set_title(f"{title} (shaded: curriculum stages)")
    a.legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
