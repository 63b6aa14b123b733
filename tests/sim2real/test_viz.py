"""rerun recordings of a simulated episode and of a replay, read back from the .rrd files."""

from __future__ import annotations

import bless
import numpy as np
import scenes
from rerun.chunk import RrdReader

from psto_mj.policies.learned import LearnedPolicy
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_env
from psto_mj.viz.recording import EpisodeRerun, intent_image, lidar_image

STEPS = 4


def read_rrd(path) -> tuple[str, dict[str, int], dict[str, list]]:
    """(application id, rows per entity, scalar values per entity) of a recording file."""
    reader = RrdReader(path)
    (store_entry,) = reader.recordings()
    rows: dict[str, int] = {}
    scalars: dict[str, list] = {}
    for chunk in reader.store().stream().to_chunks():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:
            values = batch.column(batch.schema.names.index("Scalars:scalars")).to_pylist()
            scalars.setdefault(chunk.entity_path, []).extend(v[0] for v in values)
    return store_entry.application_id, rows, scalars


def test_episode_recording(tmp_path):
    env = make_env(2, 3, 1.0, seed=1, episode_steps=STEPS)
    path = tmp_path / "episode.rrd"
    viz = EpisodeRerun(path, env.task)
    actions = []

    def on_step(env_, ts, action):
        viz.log_step(env_.task, ts, action)
        if action is not None:
            actions.append(np.asarray(action)[0, 0])

    run_episode(env, LearnedPolicy(scenes.POLICY), seed=1, callback=on_step)
    viz.close()
    viz.close()  # idempotent
    app, rows, scalars = read_rrd(path)
    assert app == "psto_mj_episode"
    for i in (0, 1):
        assert rows[f"/psto/pursuer_{i}/lidar"] == rows[f"/psto/pursuer_{i}/intent"] == STEPS + 1
        assert rows[f"/world/pursuer_{i}/cloud"] == STEPS + 1
        assert rows[f"/action/pursuer_{i}/vx"] == STEPS
    assert rows["/world/evader"] == STEPS + 1 and rows["/world/trace/evader"] == STEPS
    assert rows["/world/arena"] == 1 and rows["/world/obstacles"] == 1
    assert rows["/reward/total"] == STEPS and rows["/events"] == 1  # the outcome
    np.testing.assert_allclose(scalars["/action/pursuer_0/vx"], actions)


def test_replay_recording(tmp_path):
    code, err = bless.replay_case("drops", tmp_path / "r.npz", extra=["--rrd", str(tmp_path / "r.rrd")])
    assert code == 0, err
    app, rows, scalars = read_rrd(tmp_path / "r.rrd")
    frames = len(np.load(tmp_path / "r.npz")["t"])
    assert app == "psto_mj_replay"
    assert rows["/psto/pursuer_0/lidar"] == rows["/world/pursuer_1/cloud"] == frames
    assert rows["/world/arena"] == 1 and rows["/world/evader"] < frames  # the evader topic has a gap
    with np.load(tmp_path / "r.npz") as z:
        np.testing.assert_allclose(scalars["/action/pursuer_1/vy"], z["action"][:, 1, 1])
        np.testing.assert_array_equal(scalars["/observed/pursuer_0"], z["evader_observed"][:, 0])


def test_psto_images():
    ch = np.zeros((6, 120), np.float32)
    ch[0, 5], ch[5, 7] = 10.0, 5.0
    img = lidar_image(ch, 10.0)
    assert img.dtype == np.uint8 and img[5, 5] == 255 and img[0, 7] == 127  # row 0 (lowest) at the bottom
    intent = np.zeros((6, 120), np.float32)
    intent[2, 3], intent[2, 4] = 0.5, -2.0
    rgb = intent_image(intent)
    assert rgb.shape == (6, 120, 3) and rgb[3, 3, 0] == 127 and rgb[3, 4, 2] == 255 and rgb[3, 4, 0] == 0
