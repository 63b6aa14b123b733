"""The PSTO paper's published results, for reference.

- :data:`TABLE_I`: Table I, "Comparison of Ours (PSTO) against baselines in the 2-vs-1
  scenario", every column: per method, per evader speed (m/s), one (SR %, CT steps) pair per
  obstacle count in :data:`TABLE_I_OBSTACLES`; CT is ``None`` where the paper prints "-"
  (no capture).
- :data:`TABLE_II`: Table II, "Scalability of the PSTO policy across team sizes at
  v = 2.0 m/s": per (obstacles, team size), (SR %, CT steps).

Transcribed from the LaTeX source of the tables (bold marks dropped). The paper reports
150 rollouts per condition, although many of its percentages are multiples of 1/144.
"""

from __future__ import annotations

import math

from psto_mj.policies import ONBOARD_TEACHER_NAME, SOLO_NAME, TEACHER_NAME

TABLE_I_OBSTACLES = (0, 3, 6, 9)
TABLE_II_SPEED = 2.0
CT_TOLERANCE = 0.15
"""How far a capture time may be from the paper's, as a fraction of it, to count as matching."""

# fmt: off
TABLE_I: dict[str, dict[float, tuple[tuple[float, float | None], ...]]] = {
    "PSTO": {
        0.8: ((100.00, 125.00), (100.00, 122.13), (99.31, 116.88), (95.14, 114.55)),
        1.0: ((100.00, 125.70), (99.31, 125.17), (97.92, 117.65), (95.83, 118.93)),
        1.2: ((100.00, 125.90), (98.61, 125.70), (100.00, 121.00), (95.83, 120.03)),
        1.4: ((100.00, 125.30), (98.61, 126.32), (97.22, 121.57), (94.44, 122.83)),
        1.6: ((100.00, 126.90), (97.92, 126.88), (97.22, 124.42), (95.14, 122.67)),
    },
    "Angelani": {
        0.8: ((100.00, 105.80), (97.22, 119.05), (90.28, 128.47), (84.63, 129.02)),
        1.0: ((16.67, 88.00), (41.67, 133.35), (59.72, 146.05), (63.89, 146.75)),
        1.2: ((0.00, None), (37.50, 151.13), (48.91, 160.72), (55.56, 147.67)),
        1.4: ((0.00, None), (37.50, 157.83), (45.98, 156.50), (54.86, 157.27)),
        1.6: ((0.00, None), (38.89, 166.98), (47.86, 167.05), (54.53, 166.17)),
    },
    "APF": {
        0.8: ((100.00, 115.60), (95.83, 116.47), (92.36, 115.38), (89.58, 112.97)),
        1.0: ((0.00, None), (31.94, 138.78), (48.28, 152.20), (59.03, 137.47)),
        1.2: ((0.00, None), (36.81, 144.38), (43.75, 148.52), (54.17, 137.98)),
        1.4: ((0.00, None), (38.19, 153.05), (42.60, 157.90), (49.31, 143.90)),
        1.6: ((0.00, None), (39.58, 161.85), (43.03, 160.92), (49.37, 150.00)),
    },
    "Janosov": {
        0.8: ((100.00, 131.10), (93.06, 127.13), (89.58, 123.48), (81.94, 123.07)),
        1.0: ((100.00, 157.00), (90.28, 151.72), (81.25, 147.38), (70.14, 148.03)),
        1.2: ((66.67, 165.30), (54.86, 170.58), (55.56, 173.05), (54.17, 175.00)),
        1.4: ((0.00, None), (20.14, 206.37), (25.69, 212.42), (32.64, 191.32)),
        1.6: ((0.00, None), (15.28, 211.68), (18.48, 206.72), (21.23, 208.60)),
    },
    "OPEN": {
        0.8: ((100.00, 136.30), (98.81, 129.20), (98.41, 129.13), (98.47, 124.70)),
        1.0: ((100.00, 138.00), (97.62, 131.70), (98.02, 132.31), (98.47, 129.33)),
        1.2: ((100.00, 137.80), (98.21, 134.53), (98.81, 135.70), (97.96, 131.53)),
        1.4: ((100.00, 141.40), (97.62, 137.12), (98.41, 139.10), (98.98, 134.44)),
        1.6: ((100.00, 143.90), (97.62, 141.78), (96.83, 141.08), (97.96, 138.39)),
    },
    "1-vs-1": {
        0.8: ((100.00, 133.90), (95.11, 128.88), (96.53, 122.57), (90.97, 121.95)),
        1.0: ((0.00, None), (47.55, 146.78), (72.86, 136.27), (81.94, 134.73)),
        1.2: ((0.00, None), (50.30, 145.92), (69.26, 138.30), (75.69, 136.37)),
        1.4: ((0.00, None), (48.25, 149.40), (67.69, 141.27), (72.22, 135.50)),
        1.6: ((0.00, None), (47.55, 153.82), (65.07, 142.50), (72.04, 137.15)),
    },
    "Purely Reactive": {
        0.8: ((100.00, 136.00), (88.19, 133.30), (87.35, 129.47), (85.96, 136.88)),
        1.0: ((79.17, 148.30), (72.22, 145.22), (81.79, 142.07), (79.68, 140.10)),
        1.2: ((66.67, 144.40), (68.06, 144.73), (75.54, 146.52), (77.63, 143.27)),
        1.4: ((62.50, 142.50), (64.58, 146.10), (71.83, 146.03), (75.00, 146.77)),
        1.6: ((79.17, 175.40), (65.28, 158.90), (72.55, 154.67), (75.54, 148.60)),
    },
    "Velocity-Aware": {
        0.8: ((100.00, 137.20), (99.31, 136.95), (97.92, 126.55), (96.53, 128.35)),
        1.0: ((100.00, 139.80), (96.53, 139.35), (95.08, 130.13), (94.44, 130.27)),
        1.2: ((100.00, 138.90), (97.92, 139.87), (93.69, 132.35), (93.75, 134.15)),
        1.4: ((100.00, 139.50), (98.61, 141.38), (93.60, 134.98), (95.83, 137.03)),
        1.6: ((100.00, 140.10), (97.22, 142.40), (92.21, 137.50), (94.44, 140.55)),
    },
    "Separated-Input": {
        0.8: ((100.00, 142.00), (97.92, 146.30), (97.22, 142.05), (90.28, 143.30)),
        1.0: ((100.00, 142.30), (97.92, 143.18), (93.75, 144.37), (90.97, 148.37)),
        1.2: ((100.00, 142.60), (97.92, 144.10), (94.44, 144.55), (90.28, 146.65)),
        1.4: ((100.00, 143.10), (97.92, 144.43), (93.75, 144.15), (89.58, 146.75)),
        1.6: ((95.83, 145.00), (96.53, 146.43), (93.75, 144.37), (91.58, 146.55)),
    },
}

TABLE_II: dict[tuple[int, int], tuple[float, float]] = {
    (0, 2): (100.00, 129.50), (0, 3): (100.00, 110.20), (0, 4): (100.00, 107.90),
    (3, 2): (95.00, 127.22), (3, 3): (93.30, 108.94), (3, 4): (91.49, 101.17),
    (6, 2): (91.67, 125.24), (6, 3): (91.52, 108.92), (6, 4): (89.84, 102.97),
}
# fmt: on

CONTROLLER_COLUMNS = {"psto": "PSTO", "angelani": "Angelani", "apf": "APF", "janosov": "Janosov"}
"""Our controller names -> the paper's column; trained policies (checkpoint or ONNX paths) map to
PSTO, see :func:`paper_column`."""
BASELINE_COLUMNS = {
    "reactive": "Purely Reactive",
    "velocity": "Velocity-Aware",
    "separated": "Separated-Input",
    "open": "OPEN",
}
"""Learned baselines (by name, or a checkpoint's actor kind) -> the paper's column."""


TABLES: dict[str, dict[str, str]] = {
    # Table I: every method of the paper, 2-vs-1, in the paper's column order.
    "paper-1": {
        "controllers": "psto,angelani,apf,janosov,open,psto-1v1,reactive,velocity,separated",
        "speeds": "0.8,1.0,1.2,1.4,1.6",
        "obstacles": "0,3,6,9",
        "team_sizes": "2",
    },
    # Table II: the one policy for 2, 3 and 4 pursuers against a 2.0 m/s evader.
    "paper-2": {"controllers": "psto", "speeds": "2.0", "obstacles": "0,3,6", "team_sizes": "2,3,4"},
}
"""The paper's tables as evaluation grids (``python -m psto_mj.evaluate --table NAME``)."""


def paper_column(controller: str, learned: bool = False, kind: str | None = None) -> str | None:
    """The paper's method for one of our controllers: heuristics by name, the privileged-state
    teacher -> OPEN (the paper's SOTA on ground-truth states), the shipped policy alone -> 1-vs-1,
    an MLP baseline (by name, or a policy file whose actor ``kind`` is one) -> its column, any
    other learned policy -> PSTO."""
    if controller.lower() in (TEACHER_NAME, ONBOARD_TEACHER_NAME):
        return "OPEN"
    if controller.lower() == SOLO_NAME:
        return "1-vs-1"
    baseline = BASELINE_COLUMNS.get(controller.lower()) or BASELINE_COLUMNS.get(kind or "")
    if learned and baseline:
        return baseline
    if learned:
        return "PSTO"
    return CONTROLLER_COLUMNS.get(controller.lower())


def paper_value(
    method: str, speed: float, obstacles: int, team_size: int
) -> tuple[float, float | None] | None:
    """The paper's (SR %, CT steps) for a method in one condition, or None where it reports none.

    Table I gives every method in 2-vs-1; Table II gives PSTO at 2.0 m/s for 2-4 pursuers.
    """
    speed = round(float(speed), 3)
    if method == "PSTO" and speed == TABLE_II_SPEED and (obstacles, team_size) in TABLE_II:
        return TABLE_II[(obstacles, team_size)]
    rows = TABLE_I.get(method, {})
    if team_size != 2 or speed not in rows or obstacles not in TABLE_I_OBSTACLES:
        return None
    return rows[speed][TABLE_I_OBSTACLES.index(obstacles)]


def ct_matches(ct: float, paper_ct: float | None) -> bool:
    """Whether a capture time is within :data:`CT_TOLERANCE` of the paper's (False if either is missing)."""
    if paper_ct is None or math.isnan(ct):
        return False
    return abs(ct - paper_ct) <= CT_TOLERANCE * paper_ct
