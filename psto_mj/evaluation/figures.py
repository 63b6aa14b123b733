"""Top-down figures of an evaluation's failed episodes (``python -m psto_mj.evaluate
--failure-figures N``), each with the ``python -m psto_mj.render`` command that flies it again.

An episode is fixed by its seed and its cell's task, so the figure is drawn by flying the episode
once more in this process; that it ended as the grid recorded it (outcome and steps) is checked
and written beside it.
"""

from __future__ import annotations

import json
import re
import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from psto_mj.evaluation.grid import Condition, ControllerSpec, EpisodeRecord, cell_config
from psto_mj.viz.trajectory import plot_track, record_track

__all__ = ["FailureFigure", "failure_figures", "render_command"]

FOLDER = "failures"
"""Where under the evaluation's output the figures and their index (``index.md``) go."""


@dataclass(frozen=True)
class FailureFigure:
    record: EpisodeRecord
    path: Path
    command: str
    reproduced: bool
    """Whether flying the episode again ended as the grid recorded it."""


def render_command(spec: ControllerSpec, cond: Condition, seed: int, extra: dict[str, Any], out: str) -> str:
    """The render command that flies episode ``seed`` of ``cond`` as the grid flew it (``extra``:
    the TaskConfig overrides beyond what the controller carries itself)."""
    argv = ["python", "-m", "psto_mj.render", "--controller", spec.source, "--pursuers", str(cond.team_size)]
    argv += ["--obstacles", str(cond.obstacles), "--evader-speed", f"{cond.speed:g}", "--seed", str(seed)]
    for key, value in extra.items():
        argv += ["--override", f"{key}={json.dumps(value, separators=(',', ':'))}"]
    return shlex.join([*argv, "--out", out])


def _extra(spec: ControllerSpec, controller: Any, overrides: dict[str, Any]) -> dict[str, Any]:
    """What the grid added to the controller's own task: the protocol's settings (``perception``
    off for a heuristic under ``--protocol paper``), then the run's ``--override`` values."""
    from psto_mj.policies.base import flight_task

    own = flight_task(controller)
    added = {k: v for k, v in json.loads(spec.task_overrides).items() if own.get(k) != v}
    return {**added, **overrides}


def _file_name(record: EpisodeRecord) -> str:
    label = re.sub(r"[^A-Za-z0-9_.+-]+", "_", record.controller)
    return f"{label}_v{record.speed:g}_o{record.obstacles}_t{record.team_size}_ep{record.episode}.png"


def failure_figures(
    out: Path,
    specs: Sequence[ControllerSpec],
    records: Sequence[EpisodeRecord],
    overrides: dict[str, Any],
    per_cell: int,
) -> list[FailureFigure]:
    """Draw the first ``per_cell`` failed episodes of every controller and cell under
    ``out/failures/``, and list them with their render commands in ``out/failures/index.md``."""
    from psto_mj.policies import make_controller
    from psto_mj.tasks import make_env

    figures: list[FailureFigure] = []
    folder = out / FOLDER
    by_label = {s.label: s for s in specs}
    chosen: dict[tuple[str, Condition], list[EpisodeRecord]] = {}
    for r in records:
        if r.outcome != "capture":
            picked = chosen.setdefault((r.controller, r.condition), [])
            if len(picked) < per_cell:
                picked.append(r)
    for (label, cond), picked in chosen.items():
        spec = by_label[label]
        controller = make_controller(spec.source)
        env = make_env(config=cell_config(spec, cond, overrides), seed=0)
        extra = _extra(spec, controller, overrides)
        for r in picked:
            track = record_track(env, controller, seed=r.seed)
            path = folder / _file_name(r)
            title = (
                f"{label}: {cond.team_size} pursuers, {cond.obstacles} obstacles, evader {cond.speed:g} m/s"
            )
            plot_track(track, path, f"{title}, episode {r.episode} (seed {r.seed})")
            again = (track.outcome, len(track.positions) - 1) == (r.outcome, r.steps)
            figures.append(
                FailureFigure(r, path, render_command(spec, cond, r.seed, extra, path.name), again)
            )
    _write_index(folder, figures)
    return figures


def _write_index(folder: Path, figures: Sequence[FailureFigure]) -> None:
    lines = [
        "# Failed episodes, drawn from above",
        "",
        "Each figure flies the episode again; its render command (run from any directory) flies",
        "it once more. *again* says whether it ended as the grid recorded it.",
        "",
        "| controller | speed | obstacles | team | episode | outcome | steps | again | figure |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for f in figures:
        r = f.record
        row = (r.controller, f"{r.speed:g}", r.obstacles, r.team_size, r.episode, r.outcome, r.steps)
        cells = " | ".join(map(str, row))
        lines.append(f"| {cells} | {'yes' if f.reproduced else 'NO'} | [{f.path.name}]({f.path.name}) |")
    if figures:
        lines += ["", "Render commands:", "", "```bash", *(f.command for f in figures), "```"]
    else:
        lines += ["", "No episode failed."]
    lines.append("")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "index.md").write_text("\n".join(lines))
