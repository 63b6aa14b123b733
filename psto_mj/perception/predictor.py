"""Evader trajectory predictors: the future waypoints of the PSTO's evader channel.

A predictor is fed, once per policy step, each pursuer's effective evader position (the
paper's eq. 4, world frame, NaN while the pursuer has never seen the evader) and returns
``horizon`` future waypoints per pursuer.

Two kinds: :class:`ConstantVelocityPredictor` (``cv``) and :class:`LSTMPredictor` (``lstm``,
the paper's Sec. III-B-2 (ii)). The LSTM is trained by ``python -m psto_mj.predictor_train``
(see :mod:`psto_mj.predictor_train`, which also holds its torch definition ``EvaderLSTM``); its
weights ship as ``psto_mj/data/evader_lstm.npz`` and run here with numpy, so that predicting
needs neither torch nor its per-call overhead.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

WEIGHTS_NAME = "evader_lstm.npz"
"""File name of the shipped LSTM weights inside ``psto_mj/data``."""
REGENERATE = "python -m psto_mj.predictor_train --out psto_mj/data/evader_lstm.npz"
"""The command that trains the LSTM and writes its weights (quoted in error messages)."""
FORMAT_VERSION = 1
N_FEATURES = 5
"""LSTM inputs per step: displacement since the previous step (2), position (2) and distance
from the arena centre (1), see :func:`lstm_features`."""


EXPECTED_ARRAYS = (
    "lstm.weight_ih_l0",
    "lstm.weight_hh_l0",
    "lstm.bias_ih_l0",
    "lstm.bias_hh_l0",
    "head.0.weight",
    "head.0.bias",
    "head.2.weight",
    "head.2.bias",
)
"""``state_dict`` names of :class:`psto_mj.predictor_train.EvaderLSTM` stored in the weight file."""


class PredictorWeightsError(RuntimeError):
    """The LSTM weight file is missing, unreadable or does not fit the requested predictor."""


# --------------------------------------------------------------------------------------------
# Features and output decoding, shared by training (torch tensors) and inference (numpy)
# --------------------------------------------------------------------------------------------


def lstm_features(disp: Any, pos: Any, disp_scale: float, radius: float, cat: Callable[..., Any]) -> Any:
    """LSTM input (..., N_FEATURES) from planar displacement and position (..., 2), m.

    Works on numpy arrays (``cat=np.concatenate``) and torch tensors (``cat=torch.cat``) alike,
    so training and inference cannot drift apart. The displacement makes the model translation
    invariant; the position relative to the arena centre is legitimate extra knowledge (the wall
    is known) and lets it anticipate the evader's wall avoidance.
    """
    r = (pos[..., 0:1] ** 2 + pos[..., 1:2] ** 2) ** 0.5
    return cat([disp / disp_scale, pos / radius, r / radius], -1)


def lstm_decode(head: Any, disp: Any, steps: Any, disp_scale: float) -> Any:
    """Future displacements (..., H, 2), m, from the head output (..., 2H) and the last step.

    The head predicts a correction to constant-velocity extrapolation of the last displacement
    (``steps`` = 1..H as an (H, 1) array of the same kind as ``head``): CV is a strong prior at
    these horizons, so the network only has to learn where the evader turns.
    """
    return steps * disp[..., None, :] + head.reshape(*head.shape[:-1], -1, 2) * disp_scale


# --------------------------------------------------------------------------------------------
# Constant velocity
# --------------------------------------------------------------------------------------------


class ConstantVelocityPredictor:
    """Extrapolates the effective position with the tracked velocity (held while unobserved).

    Args:
        horizon: number of future waypoints.
        dt: time between waypoints (the policy period), s.
    """

    def __init__(self, horizon: int, dt: float) -> None:
        self.horizon, self.dt = int(horizon), float(dt)
        self.reset(1)

    def reset(self, num_agents: int) -> None:
        self._vel = np.zeros((num_agents, 3))

    def step(self, p_eff: np.ndarray, vel: np.ndarray, vel_valid: np.ndarray) -> np.ndarray:
        """Waypoints (N, horizon, 3); NaN rows for agents without an effective position."""
        self._vel[vel_valid] = vel[vel_valid]
        self._vel[:, 2] = 0.0  # planar pursuit: the evader holds its altitude
        k = np.arange(1, self.horizon + 1) * self.dt
        return p_eff[:, None, :] + self._vel[:, None, :] * k[None, :, None]


# --------------------------------------------------------------------------------------------
# LSTM
# --------------------------------------------------------------------------------------------


def default_weights_path() -> Path:
    """Where the shipped weights live (inside the installed package)."""
    return Path(str(resources.files("psto_mj") / "data" / WEIGHTS_NAME))


def load_weights(path: str | Path | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays (torch ``state_dict`` names) and metadata of an LSTM weight file.

    Raises :class:`PredictorWeightsError`, naming the command that regenerates the file, when it
    is missing or is not a weight file of this format.
    """
    path = default_weights_path() if path is None else Path(path)
    hint = f"regenerate it with `{REGENERATE}` (or pass another file)"
    if not path.is_file():
        raise PredictorWeightsError(f"evader LSTM weights not found at {path}; {hint}")
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: np.asarray(f[k]) for k in f.files}
        meta = json.loads(str(arrays.pop("meta")))
        if meta.get("format") != FORMAT_VERSION:
            raise ValueError(f"format {meta.get('format')!r}, expected {FORMAT_VERSION}")
        for key in EXPECTED_ARRAYS:
            if key not in arrays:
                raise ValueError(f"array {key!r} missing")
        for key in ("hidden", "horizon", "dt", "disp_scale", "arena_radius"):
            if key not in meta:
                raise ValueError(f"metadata {key!r} missing")
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, json.JSONDecodeError) as e:
        raise PredictorWeightsError(f"evader LSTM weights at {path} are unreadable ({e}); {hint}") from e
    return arrays, meta


class LSTMPredictor:
    """The paper's LSTM evader predictor, stepped incrementally with numpy.

    One LSTM cell step per agent and call: the hidden state summarises the agent's history of
    effective positions since its first finite one, so a call costs O(1) and equals running the
    torch module over the whole history. Planar: the evader holds its altitude, so waypoints keep
    the z of the current effective position.

    Args:
        horizon: number of future waypoints (at most the trained horizon; fewer are the first ones).
        dt: time between waypoints, s; must be the trained step.
        weights: weight file (default: the shipped ``psto_mj/data/evader_lstm.npz``).
    """

    def __init__(self, horizon: int, dt: float, weights: str | Path | None = None) -> None:
        arrays, meta = load_weights(weights)
        self.meta = meta
        self.horizon, self.dt = int(horizon), float(dt)
        if not 1 <= self.horizon <= int(meta["horizon"]):
            raise PredictorWeightsError(
                f"LSTM predictor trained for horizon {meta['horizon']}, asked for {self.horizon}; "
                f"retrain with `{REGENERATE} --horizon {self.horizon}`"
            )
        if abs(self.dt - float(meta["dt"])) > 1e-9:
            raise PredictorWeightsError(
                f"LSTM predictor trained with step {meta['dt']} s, asked for {self.dt} s; retrain it"
            )
        self.hidden = int(meta["hidden"])
        self._scale = float(meta["disp_scale"])
        self._radius = float(meta["arena_radius"])
        a = {k: v.astype(np.float64) for k, v in arrays.items()}
        nh, nk = self.hidden, self.horizon
        try:
            # One matmul for both LSTM products; i, f, o gates use sigmoid(x) = (1 + tanh(x / 2)) / 2,
            # so a single tanh covers all four gates.
            w = np.concatenate([a["lstm.weight_ih_l0"], a["lstm.weight_hh_l0"]], axis=1).T
            b = a["lstm.bias_ih_l0"] + a["lstm.bias_hh_l0"]
            if w.shape != (N_FEATURES + nh, 4 * nh) or b.shape != (4 * nh,):
                raise ValueError(f"LSTM weights of shape {w.shape}, expected {(N_FEATURES + nh, 4 * nh)}")
            pre = np.full(4 * nh, 0.5)
            pre[2 * nh : 3 * nh] = 1.0  # the cell candidate g is a plain tanh
            self._w, self._b, self._pre = w * pre, b * pre, pre
            self._w1, self._b1 = a["head.0.weight"].T, a["head.0.bias"]
            # Keep only the requested horizon's outputs.
            self._w2, self._b2 = a["head.2.weight"][: 2 * nk].T, a["head.2.bias"][: 2 * nk]
            if self._w1.shape[0] != nh or self._w2.shape != (self._w1.shape[1], 2 * nk):
                raise ValueError("head weights do not fit the LSTM")
        except ValueError as e:
            raise PredictorWeightsError(
                f"evader LSTM weights are inconsistent ({e}); regenerate with `{REGENERATE}`"
            ) from e
        self._steps = np.arange(1, nk + 1, dtype=np.float64)[:, None]
        self.reset(1)

    def reset(self, num_agents: int) -> None:
        """Forget all histories; ``num_agents`` rows from now on."""
        n, nh = int(num_agents), self.hidden
        self._h = np.zeros((n, nh))
        self._c = np.zeros((n, nh))
        self._prev = np.zeros((n, 2))
        self._started = np.zeros(n, dtype=bool)

    def _cell(self, x: np.ndarray, h: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, ...]:
        nh = self.hidden
        t = np.tanh(np.concatenate([x, h], axis=1) @ self._w + self._b)
        sig_if = 0.5 * t[:, : 2 * nh] + 0.5
        c = sig_if[:, nh:] * c + sig_if[:, :nh] * t[:, 2 * nh : 3 * nh]
        h = (0.5 * t[:, 3 * nh :] + 0.5) * np.tanh(c)
        y = np.tanh(h @ self._w1 + self._b1) @ self._w2 + self._b2
        return h, c, y

    def step(
        self, p_eff: np.ndarray, vel: np.ndarray | None = None, vel_valid: np.ndarray | None = None
    ) -> np.ndarray:
        """Waypoints (N, horizon, 3) from this step's effective positions (N, 3).

        Rows with a non-finite position get NaN waypoints and leave that agent's state untouched
        (before its first position it stays zero). ``vel`` / ``vel_valid`` are accepted for the
        common predictor interface and unused: the LSTM sees positions only (eq. 4's history).
        """
        p = np.asarray(p_eff, dtype=np.float64)
        n = p.shape[0]
        if n != self._h.shape[0]:
            raise ValueError(f"p_eff has {n} rows; the predictor was reset for {self._h.shape[0]}")
        out = np.full((n, self.horizon, 3), np.nan)
        live = np.isfinite(p).all(axis=1)
        every = bool(live.all())
        if not every and not live.any():
            return out
        rows = slice(None) if every else live
        xy = p[rows, :2]
        # The first position of a history has no displacement yet: zero, as in training.
        disp = np.where(self._started[rows, None], xy - self._prev[rows], 0.0)
        x = lstm_features(disp, xy, self._scale, self._radius, np.concatenate)
        h, c, y = self._cell(x, self._h[rows], self._c[rows])
        self._h[rows], self._c[rows], self._prev[rows] = h, c, xy
        self._started[rows] = True
        out[rows, :, :2] = xy[:, None, :] + lstm_decode(y, disp, self._steps, self._scale)
        out[rows, :, 2] = p[rows, 2:3]
        return out

    def run(self, positions: np.ndarray) -> np.ndarray:
        """Predictions (T, horizon, 3) along one track (T, 3) from a fresh history (for evaluation)."""
        self.reset(1)
        return np.concatenate([self.step(p[None]) for p in np.asarray(positions, dtype=np.float64)])


def make_predictor(kind: str, horizon: int, dt: float, weights: str | Path | None = None):
    """The predictor named ``kind`` (``cv``; ``lstm`` loads the shipped weights, or ``weights``)."""
    if kind == "cv":
        return ConstantVelocityPredictor(horizon, dt)
    if kind == "lstm":
        return LSTMPredictor(horizon, dt, weights)
    raise ValueError(f"unknown evader predictor {kind!r}; choose 'cv' or 'lstm'")
