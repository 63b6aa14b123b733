"""Evader predictors: CV exactness, LSTM interface and NaN handling, numpy inference against the
torch module, shipped weights against constant velocity on fresh simulated episodes, bad files."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from psto_mj.perception.predictor import (
    REGENERATE,
    ConstantVelocityPredictor,
    LSTMPredictor,
    PredictorWeightsError,
    default_weights_path,
    make_predictor,
)
from psto_mj.training.predictor_data import simulate_track
from psto_mj.training.predictor_fit import DISP_SCALE, EvaderLSTM, FitConfig, closed_loop

DT, H = 0.1, 10


def curvy_track(n: int, seed: int = 0) -> np.ndarray:
    """A smooth planar track (T, 3) at 1 m altitude, ~1.5 m/s, inside the arena."""
    rng = np.random.default_rng(seed)
    heading = np.cumsum(rng.normal(0.0, 0.15, n))
    xy = np.cumsum(0.15 * np.stack([np.cos(heading), np.sin(heading)], -1), axis=0) + rng.uniform(-2, 2, 2)
    return np.column_stack([xy, np.ones(n)])


@pytest.fixture(scope="module")
def lstm() -> LSTMPredictor:
    return LSTMPredictor(H, DT)


def test_cv_exact_on_constant_velocity_track() -> None:
    cv = make_predictor("cv", H, DT)
    assert isinstance(cv, ConstantVelocityPredictor)
    cv.reset(2)
    v = np.array([[1.2, -0.4, 0.0], [0.0, 2.0, 0.0]])
    p0 = np.array([[1.0, 2.0, 1.0], [-3.0, 0.5, 1.2]])
    for t in range(5):
        p = p0 + v * t * DT
        out = cv.step(p, v, np.array([True, True]))
        truth = p[:, None] + v[:, None] * (np.arange(1, H + 1) * DT)[None, :, None]
        np.testing.assert_allclose(out, truth, atol=1e-12)


def test_lstm_shapes_nan_rows_and_altitude(lstm: LSTMPredictor) -> None:
    assert isinstance(make_predictor("lstm", H, DT), LSTMPredictor)
    lstm.reset(4)
    track = curvy_track(6)
    p = np.full((4, 3), np.nan)
    p[1] = track[0]
    out = lstm.step(p, np.zeros((4, 3)), np.array([False, True, False, False]))
    assert out.shape == (4, H, 3)
    assert np.isnan(out[[0, 2, 3]]).all() and np.isfinite(out[1]).all()
    np.testing.assert_array_equal(out[1, :, 2], track[0, 2])  # waypoints keep the current altitude
    # Never-seen agents keep a zero state until their first position.
    assert not lstm._h[[0, 2, 3]].any() and not lstm._c[[0, 2, 3]].any()
    assert lstm._h[1].any()
    with pytest.raises(ValueError, match="rows"):
        lstm.step(np.zeros((3, 3)))


def test_lstm_incremental_equals_torch_full_sequence(lstm: LSTMPredictor) -> None:
    """Agents that start at different steps each equal the module run over their own history."""
    model = EvaderLSTM.from_npz(default_weights_path()).double()
    tracks = [curvy_track(40, seed) for seed in range(3)]
    starts = [0, 5, 17]
    lstm.reset(3)
    got = np.full((3, 40, H, 3), np.nan)
    for t in range(40):
        p = np.full((3, 3), np.nan)
        for i, s in enumerate(starts):
            if t >= s:
                p[i] = tracks[i][t]
        got[:, t] = lstm.step(p)
    for i, s in enumerate(starts):
        assert np.isnan(got[i, :s]).all()
        xy = torch.from_numpy(tracks[i][s:, :2])[None]
        with torch.no_grad():
            disp = model.predict(xy, lstm.meta["disp_scale"], lstm.meta["arena_radius"])[0].numpy()
        want = tracks[i][s:, None, :2] + disp
        np.testing.assert_allclose(got[i, s:, :, :2], want, atol=1e-9)
    # The float32 module (as trained) agrees within 1e-5 m.
    with torch.no_grad():
        disp32 = model.float().predict(torch.from_numpy(tracks[0][:, :2]).float()[None], DISP_SCALE, 9.0)
    np.testing.assert_allclose(got[0, :, :, :2], tracks[0][:, None, :2] + disp32[0].numpy(), atol=1e-5)


def test_closed_loop_without_occlusion_is_the_clean_forward() -> None:
    torch.manual_seed(0)
    model = EvaderLSTM(16, H).double()
    xy = torch.from_numpy(np.stack([curvy_track(30, s)[:, :2] for s in range(4)]))
    occ = torch.zeros(4, 30, dtype=torch.bool)
    eff, pred = closed_loop(model, xy, occ, torch.zeros(4, dtype=torch.long), DISP_SCALE, 9.0)
    torch.testing.assert_close(eff, xy)
    torch.testing.assert_close(pred, model.predict(xy, DISP_SCALE, 9.0))
    # Occluded steps take the previous first waypoint (no coasting) and never the truth.
    occ[:, 10:15] = True
    eff, pred = closed_loop(model, xy, occ, torch.zeros(4, dtype=torch.long), DISP_SCALE, 9.0)
    torch.testing.assert_close(eff[:, 10:15], eff[:, 9:14] + pred[:, 9:14, 0])
    assert FitConfig().occluded_fraction > 0


def test_shorter_horizon_is_a_prefix(lstm: LSTMPredictor) -> None:
    short = LSTMPredictor(4, DT)
    track = curvy_track(20, 3)
    lstm.reset(1)
    short.reset(1)
    for p in track:
        np.testing.assert_allclose(short.step(p[None]), lstm.step(p[None])[:, :4], atol=1e-12)


def _ade(pred: np.ndarray, xy: np.ndarray) -> np.ndarray:
    t = np.arange(1, len(xy) - H)
    fut = xy[t[:, None] + np.arange(1, H + 1)]
    return np.linalg.norm(pred[t] - fut, axis=-1).mean(axis=1)


def test_shipped_weights_beat_constant_velocity_at_1p2(lstm: LSTMPredictor) -> None:
    """Fresh episodes (seeds far from the training and held-out ones), 12 s each."""
    errs = {"lstm": [], "cv_last2": [], "cv_vel": []}
    steps = np.arange(1, H + 1)[None, :, None]
    for seed in (777_001, 777_002, 777_003):
        tr = simulate_track(seed, 1.2, episode_steps=120)
        pos = np.column_stack([tr.xy, np.full(len(tr.xy), tr.z)])
        last = np.vstack([np.zeros((1, 2)), np.diff(tr.xy, axis=0)])
        errs["lstm"].append(_ade(lstm.run(pos)[:, :, :2], tr.xy))
        errs["cv_last2"].append(_ade(tr.xy[:, None] + steps * last[:, None], tr.xy))
        errs["cv_vel"].append(_ade(tr.xy[:, None] + steps * DT * tr.vel[:, None], tr.xy))
    ade = {k: float(np.concatenate(v).mean()) for k, v in errs.items()}
    assert sum(len(e) for e in errs["lstm"]) > 100
    assert ade["lstm"] < ade["cv_last2"], ade
    assert ade["lstm"] < ade["cv_vel"], ade


def test_missing_or_bad_weights_give_a_clear_error(tmp_path) -> None:
    with pytest.raises(PredictorWeightsError, match="predictor_train") as e:
        LSTMPredictor(H, DT, tmp_path / "absent.npz")
    assert REGENERATE in str(e.value) and "not found" in str(e.value)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(PredictorWeightsError, match="unreadable.*predictor_train"):
        make_predictor("lstm", H, DT, weights=junk)
    partial = tmp_path / "partial.npz"
    np.savez(partial, x=np.zeros(3))
    with pytest.raises(PredictorWeightsError, match="unreadable"):
        LSTMPredictor(H, DT, partial)
    with pytest.raises(PredictorWeightsError, match="horizon"):
        LSTMPredictor(H + 5, DT)
    with pytest.raises(PredictorWeightsError, match="step"):
        LSTMPredictor(H, 0.05)
    with pytest.raises(ValueError, match="unknown evader predictor"):
        make_predictor("kalman", H, DT)


def test_shipped_weights_are_small() -> None:
    path = default_weights_path()
    assert path.is_file() and path.stat().st_size < 1_000_000


def test_task_runs_with_the_lstm_predictor() -> None:
    """The perception pipeline steps the LSTM (eq. 4 effective positions) inside the real task."""
    from psto_mj.tasks import make_env

    env = make_env(2, 2, 1.2, seed=0, predictor="lstm", **{"lidar.enabled": False})
    env.reset()
    assert isinstance(env.task._perception.intent.predictor, LSTMPredictor)
    for _ in range(15):
        env.step(np.zeros((2, 2)))
    pred = env.task.perception.evader_prediction
    assert pred.shape == (2, H + 1, 3) and np.isfinite(pred).all()
    # The first waypoint is within one fast step of the current effective position.
    assert np.linalg.norm(pred[:, 1, :2] - pred[:, 0, :2], axis=-1).max() < 0.5
