"""The evaluation's figures: ``success_rate.png`` and ``capture_time.png`` against evader speed, and
for a paper table one figure per speed (``speed_<v>.png``: every controller beside the paper)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from psto_mj.evaluation.grid import Condition, ControllerSpec, Metrics
from psto_mj.evaluation.metrics import ConditionMetrics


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
                refs = [s.reference(Condition(v, obs, team)) or (None, None) for v in speeds]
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


def write_speed_plots(
    out: Path, specs: Sequence[ControllerSpec], conds: Sequence[Condition], metrics: Metrics
) -> list[str]:
    """Per evader speed, SR (95 % CI bars) and CT (± std) of every controller as bars grouped by
    condition (team size and obstacle count), the paper's value of the same method a black tick
    on its bar. Returns the file names (``speed_<v>.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width = 0.8 / len(specs)
    files = []
    for speed in sorted({c.speed for c in conds}):
        cs = sorted((c for c in conds if c.speed == speed), key=lambda c: (c.team_size, c.obstacles))
        several = len({c.team_size for c in cs}) > 1
        names = [f"{c.team_size}v1, {c.obstacles}" if several else f"{c.obstacles} obst." for c in cs]
        x = np.arange(len(cs))
        fig, axes = plt.subplots(1, 2, figsize=(4 + 0.55 * len(cs) * max(len(specs), 2), 3.6))
        for ax, (kind, ylabel) in zip(
            axes, (("success_rate", "success rate (%)"), ("capture_time", "capture time (steps)"))
        ):
            for k, s in enumerate(specs):
                y, err = _series(kind, [metrics[(s.label, c)] for c in cs])
                xs = x + (k - (len(specs) - 1) / 2) * width
                ax.bar(xs, y, width, yerr=np.nan_to_num(err), color=f"C{k}", capsize=2, label=s.label)
                refs = [s.reference(c) or (None, None) for c in cs]
                yr = np.array([r[kind == "capture_time"] for r in refs], dtype=float)  # None -> nan
                ax.scatter(xs, yr, marker="_", s=120, color="black", zorder=3)
            ax.set_xticks(x, names, fontsize=8)
            ax.set_ylabel(ylabel)
            ax.grid(axis="y", alpha=0.3)
        fig.suptitle(f"evader {speed:g} m/s (black ticks: the paper's value)", fontsize=10)
        handles, labels = axes[0].get_legend_handles_labels()
        ncol = min(len(specs), 5)
        fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0.08 + 0.05 * ((len(specs) - 1) // 5), 1, 1))
        name = f"speed_{speed:g}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)
    return files
