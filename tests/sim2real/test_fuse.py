"""SharedStateEstimator.fuse: log-delivered messages go through the same filters as simulated ones."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.comms import LinkConfig, SharedStateEstimator, TrackBank, TrackerConfig

N = 3


def _states(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.normal(size=(N, 6)), rng.normal(size=6)


def test_ideal_fuse_equals_step():
    """Deliver exactly what an ideal link delivers: the estimates are identical."""
    ideal = LinkConfig(enabled=False)
    sim = SharedStateEstimator(N, ideal, TrackerConfig(), np.random.default_rng(0))
    log = SharedStateEstimator(N, ideal, TrackerConfig(), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for k in range(30):
        t = k * 0.1
        own, ev = _states(rng)
        observed = rng.random(N) < 0.4 if k < 20 else np.zeros(N, bool)  # then 1 s unobserved
        a = sim.step(t, own, ev, observed)
        # What the ideal link delivers: every own state to every other pursuer, the evader to all.
        pairs = [(r, j) for j in range(N) for r in range(N) if r != j]
        pairs += [(r, N) for r in range(N)] if observed.any() else []
        recv, subj = np.array(pairs).T
        states = np.vstack([own, ev])[subj]
        b = log.fuse(t, own, recv, subj, np.full(len(recv), t), states[:, :3], states[:, 3:])
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_kalman_fuse_is_the_track_bank():
    """With a lossy link configured, fuse runs TrackBank.update in the given order, then predicts."""
    tracker = TrackerConfig()
    est = SharedStateEstimator(2, LinkConfig(), tracker, np.random.default_rng(0))
    bank = TrackBank(2 * 3, tracker)
    own = np.array([[0.0, 0, 1, 0.5, 0, 0], [2.0, 0, 1, 0, 0.5, 0]])
    msgs = [  # (t, [(receiver, subject, stamp, pos, vel)])
        (0.1, [(0, 1, 0.02, [2.0, 0, 1], [0, 0.5, 0]), (1, 2, 0.05, [5.0, 5, 1], [1, 0, 0])]),
        (0.2, [(0, 1, 0.15, [2.0, 0.07, 1], [0, 0.5, 0]), (0, 1, 0.10, [9.0, 9, 9], [0, 0, 0])]),  # 2nd: late
        (1.5, []),
    ]
    for t, batch in msgs:
        r = np.array([m[0] for m in batch], int)
        s = np.array([m[1] for m in batch], int)
        out = est.fuse(
            t,
            own,
            r,
            s,
            [m[2] for m in batch],
            np.array([m[3] for m in batch]).reshape(-1, 3),
            np.array([m[4] for m in batch]).reshape(-1, 3),
        )
        if batch:
            bank.update(r * 3 + s, [m[2] for m in batch], [m[3] for m in batch], [m[4] for m in batch])
        pos, vel, valid = bank.predict_to(t)
        np.testing.assert_allclose(out.teammates[0, 1, :3], pos[1] * valid[1], atol=1e-12)
        np.testing.assert_allclose(out.evader[1, :3], pos[5] * valid[5], atol=1e-12)
        assert out.teammates_valid[0, 1] == valid[1] and out.evader_valid[1] == valid[5]
        np.testing.assert_array_equal(out.teammates[[0, 1], [0, 1]], own)  # own states on the diagonal
    assert est.bank.out_of_sequence[1] == 1  # the late message was discarded, as on a simulated link
    assert not out.teammates_valid[0, 1]  # 1.35 s after its last message: older than max_age


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"t": 0.0}, "must exceed"),
        ({"receivers": [3]}, "receivers must lie"),
        ({"subjects": [4]}, "subjects"),
        ({"pos": [[np.nan, 0, 0]]}, "not finite"),
        ({"own": np.zeros((2, 6))}, "own_states has shape"),
    ],
)
def test_fuse_rejects_bad_input(kwargs, match):
    est = SharedStateEstimator(N, LinkConfig(enabled=False), TrackerConfig(), np.random.default_rng(0))
    est.fuse(0.0, np.zeros((N, 6)), [], [], [], np.zeros((0, 3)), np.zeros((0, 3)))
    args = {"t": 0.1, "own": np.zeros((N, 6)), "receivers": [0], "subjects": [1], "pos": [[0.0, 0, 0]]}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        est.fuse(
            args["t"], args["own"], args["receivers"], args["subjects"], [0.1], args["pos"], [[0.0, 0, 0]]
        )
