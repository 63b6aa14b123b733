"""The evader predictor's accuracy on held-out tracks, and the markdown report of it.

ADE and FDE of the LSTM (numpy inference of the saved weights, as deployed) against
constant-velocity extrapolation, on clean histories and on occluded steps under eq. 4.
"""

from __future__ import annotations

import math
import time

import numpy as np

from psto_mj.perception.predictor import ConstantVelocityPredictor, LSTMPredictor
from psto_mj.training.predictor_data import Track


def _errors(pred: np.ndarray, xy: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-step ADE and FDE (m) of predictions (T, H, 2) at steps 1..T-1-H (full horizon known)."""
    t = np.arange(1, len(xy) - horizon)
    fut = xy[t[:, None] + np.arange(1, horizon + 1)[None]]
    d = np.linalg.norm(pred[t] - fut, axis=-1)
    return d.mean(axis=1), d[:, -1]


def evaluate_track(
    track: Track, predictor: LSTMPredictor, occ: np.ndarray, dt: float
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """ADE/FDE per step of each method on one track.

    Clean: every step observed. Occluded (``*_occ``): ``occ`` (P, T) gives P occlusion patterns,
    run as P agents through eq. 4 exactly as the pipeline does (an occluded step's effective
    position is the previous prediction's first waypoint); only occluded steps are scored.
    """
    xy, hk, n = track.xy, predictor.horizon, len(track.xy)
    pos3 = np.column_stack([xy, np.full(n, track.z)])
    steps = np.arange(1, hk + 1)[None, :, None]
    last = np.vstack([np.zeros((1, 2)), np.diff(xy, axis=0)])
    out = {
        "lstm": _errors(predictor.run(pos3)[:, :, :2], xy, hk),
        "cv_last2": _errors(xy[:, None] + steps * last[:, None], xy, hk),
        "cv_vel": _errors(xy[:, None] + steps * dt * track.vel[:, None], xy, hk),
    }
    m = occ.shape[0]
    # CV's velocity, while observed: the true one, or the last two positions when both were seen.
    vel_true = np.column_stack([track.vel, np.zeros(n)])
    vel_last2 = np.column_stack([last / dt, np.zeros(n)])
    runs = {
        "lstm_occ": (predictor, None),
        "cv_vel_occ": (ConstantVelocityPredictor(hk, dt), vel_true),
        "cv_last2_occ": (ConstantVelocityPredictor(hk, dt), vel_last2),
    }
    for key, (model, vel) in runs.items():
        model.reset(m)
        pred = np.zeros((m, n, hk, 2))
        prev = None
        for t in range(n):
            seen = ~occ[:, t]
            p = np.repeat(pos3[t : t + 1], m, axis=0)
            if prev is not None:
                p[~seen] = prev[~seen, 0]
            v_ok = seen & (~occ[:, t - 1] if t > 0 else False) if key == "cv_last2_occ" else seen
            v = np.zeros((m, 3)) if vel is None else np.repeat(vel[t : t + 1], m, axis=0)
            prev = model.step(p, v, v_ok)
            pred[:, t] = prev[:, :, :2]
        scored = [_errors(pred[j], xy, hk) for j in range(m)]
        keep = [occ[j, 1 : n - hk] for j in range(m)]
        out[key] = (
            np.concatenate([a[k] for (a, _), k in zip(scored, keep)]),
            np.concatenate([f[k] for (_, f), k in zip(scored, keep)]),
        )
    return out


def eval_occlusion(patterns: int, length: int, rng: np.random.Generator) -> np.ndarray:
    """(patterns, length) occlusion masks of an evaluation track: segments of 5-20 steps
    (0.5-2 s) starting with probability 3 % per step; the first step is observed."""
    occ = np.zeros((patterns, length), dtype=bool)
    for j, t in zip(*np.nonzero(rng.random((patterns, length)) < 0.03)):
        if t > 0:
            occ[j, t : t + rng.integers(5, 21)] = True
    return occ


def evaluate(
    tracks: list[Track], predictor: LSTMPredictor, dt: float, seed: int, patterns: int = 4
) -> dict[float, dict[str, tuple[float, float, int]]]:
    """Per evader speed and method: mean ADE, mean FDE and the number of scored steps."""
    rng = np.random.default_rng([seed, 13])
    by_speed: dict[float, dict[str, tuple[list, list]]] = {}
    for tr in tracks:
        res = evaluate_track(tr, predictor, eval_occlusion(patterns, len(tr.xy), rng), dt)
        acc = by_speed.setdefault(round(tr.speed, 3), {})
        for key, (ade, fde) in res.items():
            acc.setdefault(key, ([], []))
            acc[key][0].append(ade)
            acc[key][1].append(fde)
    table: dict[float, dict[str, tuple[float, float, int]]] = {}
    for speed in sorted(by_speed):
        row = {}
        for key, (ades, fdes) in by_speed[speed].items():
            a, f = np.concatenate(ades), np.concatenate(fdes)
            row[key] = (
                float(a.mean()) if len(a) else math.nan,
                float(f.mean()) if len(f) else math.nan,
                len(a),
            )
        table[speed] = row
    return table


def step_cost_us(predictor: LSTMPredictor, agents: int = 4, calls: int = 2000) -> float:
    """Median wall time of one :meth:`LSTMPredictor.step` for ``agents`` agents, microseconds."""
    predictor.reset(agents)
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-3, 3, (agents, 2)), np.ones(agents)])
    vel, valid = np.zeros((agents, 3)), np.ones(agents, dtype=bool)
    times = []
    for _ in range(calls):
        p[:, :2] += rng.normal(0, 0.1, (agents, 2))
        t0 = time.perf_counter()
        predictor.step(p, vel, valid)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


def _rows(table: dict, suffix: str, ratio: bool) -> list[str]:
    """Table rows per speed: ADE/FDE of the LSTM and both constant-velocity baselines."""
    out = []
    for speed, row in table.items():
        la, lf, n = row["lstm" + suffix]
        ca, cf, _ = row["cv_last2" + suffix]
        va, vf, _ = row["cv_vel" + suffix]
        cells = f"| {speed:.1f} | {n} | {la:.3f} | {lf:.3f} | {ca:.3f} | {cf:.3f} | {va:.3f} | {vf:.3f} |"
        out.append(cells + (f" {la / min(ca, va):.2f} |" if ratio else ""))
    return out


def report_markdown(table: dict[float, dict], header: list[str]) -> str:
    """The accuracy report as markdown."""
    lines = [*header, ""]
    lines += [
        "Clean histories (every step observed), all steps with the full 1 s horizon ahead:",
        "",
        "| speed (m/s) | samples | LSTM ADE | LSTM FDE | CV last-2 ADE | CV last-2 FDE "
        "| CV true-vel ADE | CV true-vel FDE | LSTM / best CV ADE |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += _rows(table, "", ratio=True)
    lines += [
        "",
        "Occluded steps under eq. 4 (the previous prediction's first waypoint is the effective position;"
        " CV holds its last velocity), occlusions of 0.5-2 s starting at 3 % per step, 4 patterns per"
        " track:",
        "",
        "| speed (m/s) | occluded samples | LSTM ADE | LSTM FDE | CV last-2 ADE | CV last-2 FDE "
        "| CV true-vel ADE | CV true-vel FDE |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += _rows(table, "_occ", ratio=False)
    lines.append("")
    lines.append(
        "ADE: mean Euclidean error over the 10 waypoints (m); FDE: error of the last one (1 s ahead)."
    )
    return "\n".join(lines) + "\n"
