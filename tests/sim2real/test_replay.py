"""Log replay: the static scene against eq. (3) and the projection, goldens, gaps, and damaged logs."""

from __future__ import annotations

import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import bless
import numpy as np
import pytest
import scenes

from psto_mj.perception.psto import PSTOConfig, project
from psto_mj.sim2real.replay import load_policy, main, replay_log
from psto_mj.tasks.config import TaskConfig
from psto_mj.tasks.lidar import LIDAR_OFFSET

CFG = PSTOConfig()


def run_case(tmp_path: Path, case: str, log: Path | None = None, extra: list[str] = ()) -> tuple[dict, str]:
    out = tmp_path / f"{case}.npz"
    code, err = bless.replay_case(case, out, log, list(extra))
    assert code == 0, err
    return bless.load(out), err


@pytest.fixture(scope="module")
def static(tmp_path_factory) -> dict:
    return run_case(tmp_path_factory.mktemp("static"), "static")[0]


def body_of(point: np.ndarray, observer: int) -> np.ndarray:
    """World point in pursuer ``observer``'s sensor frame, by hand: a yaw rotation about its LiDAR."""
    pos, yaw = scenes.STATIC_POSES[observer]
    c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
    rel = np.asarray(point) - (np.asarray(pos) + LIDAR_OFFSET)
    return np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], rel[2]])


def eq3(points: np.ndarray) -> np.ndarray:
    """The paper's eq. (3), written out: r_max - min range per (elevation, azimuth) cell, else 0."""
    out = np.zeros((CFG.rows, CFG.cols))
    for x, y, z in points:
        r = np.sqrt(x * x + y * y + z * z)
        az, el = np.degrees(np.arctan2(y, x)), np.degrees(np.arctan2(z, np.hypot(x, y)))
        if r >= CFG.r_max or not CFG.elev_min_deg <= el < CFG.elev_max_deg:
            continue
        v, h = int((el - CFG.elev_min_deg) // CFG.d_elev_deg), int((az + 180.0) // CFG.d_azim_deg)
        out[v, h] = max(out[v, h], CFG.r_max - r)
    return out


@pytest.mark.parametrize("i", [0, 1])
def test_static_lidar_channel_is_eq3(static, i):
    expected = eq3(scenes.STATIC_POINTS[i])
    assert np.count_nonzero(expected) == (3 if i == 0 else 3)  # the near/far pair shares one cell
    for frame in static["psto"]:
        np.testing.assert_allclose(frame[i, 0], expected, atol=2e-6)


@pytest.mark.parametrize("i", [0, 1])
def test_static_intent_channel_has_evader_and_teammate_where_projected(static, i):
    evader = body_of(scenes.STATIC_POSES[2][0], i)
    mate = body_of(scenes.STATIC_POSES[1 - i][0], i)
    expected = np.zeros((CFG.rows, CFG.cols))
    for p, value in ((evader, CFG.v_evader), (mate, -CFG.v_teammate)):
        rows, cols, ok = project(p, CFG)
        assert ok
        expected[rows, cols] += value / np.linalg.norm(p)  # static: every prediction step in one cell
    assert np.count_nonzero(expected) == 2
    for frame in static["psto"]:
        np.testing.assert_allclose(frame[i, 1], expected, atol=1e-6)
    assert static["evader_observed"].all()


def test_static_proprio_and_npz_layout(static):
    t, p = static["t"], static["proprio"]
    np.testing.assert_allclose(t - t[0], 0.1 * np.arange(scenes.STATIC_FRAMES), atol=1e-9)
    np.testing.assert_allclose(p[:, 1, :4], np.tile([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], (11, 1)))
    np.testing.assert_array_equal(p[:, :, 4:10], 0.0)
    np.testing.assert_array_equal(p[0, :, 10:], 0.0)  # no previous action at the first frame
    np.testing.assert_allclose(p[1:, :, 10:], static["action"][:-1], atol=1e-6)  # then the replay's own
    assert static["psto"].shape == (11, 2, 2, 6, 120) and static["psto"].dtype == np.float32
    assert static["proprio"].shape == (11, 2, 12) and static["action"].shape == (11, 2, 2)


def test_npz_holds_the_documented_arrays(tmp_path):
    run_case(tmp_path, "static")
    with np.load(tmp_path / "static.npz") as z:
        assert {"t", "t_ns", "psto", "proprio", "action", "command", "valid", "evader_observed"} <= set(z)
        assert int(z["evader"]) == 2 and z["pursuers"].tolist() == [0, 1]
        assert '"fusion": "kalman"' in str(z["info"])


@pytest.mark.parametrize("case", list(bless.CASES))
def test_golden(case, tmp_path):
    new, _ = run_case(tmp_path, case)
    assert bless.differences(new, bless.load(bless.golden_path(case))) == []


def test_drops_expire_teammates_and_keep_the_evader_prediction(tmp_path):
    out, _ = run_case(tmp_path, "drops")
    t = out["t"] - scenes.EPOCH
    mate_in_view = (out["psto"][:, 0, 1] < 0).any(axis=(1, 2))  # pursuer 0 sees pursuer 1's repulsion
    expired = (t > 1.45 + 1.0 + 0.13) & (t < 3.0)  # last message stamped 1.45 s, max_age 1 s
    assert not mate_in_view[0]  # nothing received yet at the first frame (delays >= 40 ms)
    assert mate_in_view[(t > 0.1) & (t < 1.4)].all() and not mate_in_view[expired].any()
    assert mate_in_view[t > 3.2].all()  # heard of again
    gap = (t > 2.0 + 0.13) & (t < 2.8)  # evader messages stop at 1.95 s (+ up to 120 ms delay)
    assert not out["evader_observed"][gap].any()
    assert (out["psto"][gap, :, 1] > 0).any(axis=(2, 3)).all()  # the previous prediction stands in


def test_missing_teammate_rows_are_nan_and_warned(tmp_path):
    out, err = run_case(tmp_path, "missing_teammate")
    assert out["valid"].all(axis=0).tolist() == [True, False, False]
    assert np.isnan(out["psto"][:, 1:]).all() and np.isfinite(out["psto"][:, 0]).all()
    assert "teammate only" in err and "never heard of" in err
    assert (out["psto"][:, 0, 1] < 0).any()  # pursuer 1's odometry still reaches pursuer 0


def test_lstm_predictor_and_default_policy(monkeypatch):
    import psto_mj.policies.learned as learned

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cv = replay_log(scenes.DATA / "delays", [0, 1], 2, scenes.POLICY, boundary=None, predictor="cv")
        lstm = replay_log(scenes.DATA / "delays", [0, 1], 2, scenes.POLICY, boundary=None, predictor="lstm")
        default = replay_log(scenes.DATA / "static", [0, 1], 2, scenes.POLICY, boundary=None)
    assert default.info["predictor"] == TaskConfig().predictor  # the simulator's, like the policy's training
    assert lstm.info["predictor"] == "lstm" and np.isfinite(lstm.psto).all()
    assert not np.array_equal(cv.psto[:, :, 1], lstm.psto[:, :, 1])
    np.testing.assert_array_equal(cv.psto[:, :, 0], lstm.psto[:, :, 0])
    monkeypatch.setattr(
        learned, "shipped_policy_path", lambda name="psto": Path("/nonexistent/psto_policy.pt")
    )
    with pytest.warns(UserWarning, match="untrained"):
        assert load_policy().path is None
    monkeypatch.setattr(learned, "shipped_policy_path", lambda name="psto": scenes.POLICY)
    assert load_policy().path == scenes.POLICY


# --- damaged and inconsistent logs -------------------------------------------------------------------


def test_truncated_mcap_recovers_complete_chunks(tmp_path):
    log = shutil.copytree(scenes.DATA / "sim_episode", tmp_path / "cut")
    (mcap,) = log.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * 0.6)])
    out, err = run_case(tmp_path, "sim_episode", log)
    assert "LogTruncatedWarning" in err and "cut short" in err
    gold = bless.load(bless.golden_path("sim_episode"))
    n = len(out["t"])
    assert 30 < n < len(gold["t"])
    assert (
        bless.differences({k: v[: n - 1] for k, v in out.items()}, {k: v[: n - 1] for k, v in gold.items()})
        == []
    )


def test_pointcloud2_layouts(tmp_path):
    odd = scenes.write_moving(tmp_path / "exotic", scenes.moving_events(), layout="exotic")
    out, _ = run_case(tmp_path, "delays", odd)  # big-endian float64 z y x after padding: same points
    assert bless.differences(out, bless.load(bless.golden_path("delays"))) == []
    broken = scenes.write_moving(tmp_path / "no_z", scenes.moving_events(), layout="no_z")
    code, err = bless.replay_case("delays", tmp_path / "x.npz", broken)
    assert code == 2 and not (tmp_path / "x.npz").exists()
    line = err.strip().splitlines()[-1]
    assert (
        line.startswith("error:") and "/quad0/cloud_registered_body" in line and "no field(s) ['z']" in line
    )


def test_unsorted_and_duplicated_stamps_are_repaired(tmp_path):
    events = scenes.moving_events()
    rng = np.random.default_rng(3)
    order = rng.permutation(len(events))  # storage order unrelated to stamps or receive times
    order = np.concatenate([order, order[:25]])  # and 25 messages stored twice
    log = scenes.write_moving(tmp_path / "shuffled", events, order=order)
    out, err = run_case(tmp_path, "delays", log)
    assert "LogStampWarning" in err and "repeated an earlier stamp" in err
    assert bless.differences(out, bless.load(bless.golden_path("delays"))) == []


@pytest.mark.parametrize(
    "argv, match",
    [
        (["{log}", "--pursuers", "0,1", "--evader", "7"], "/quad7/lidar_slam/odom"),
        (["/nonexistent/log", "--pursuers", "0,1", "--evader", "2"], "no such file"),
        (["{policy}", "--pursuers", "0,1", "--evader", "2"], "not a flight log"),
        (["{log}", "--pursuers", "0,1", "--evader", "2", "--policy", "/nonexistent.onnx"], "does not exist"),
        (
            ["{log}", "--pursuers", "0,1", "--evader", "2", "--arena-radius", "-1"],
            "--arena-radius: Boundary.radius must be a finite number > 0, got -1.0",
        ),
    ],
)
def test_cli_errors_are_one_line(argv, match, tmp_path, capsys):
    argv = [a.format(log=scenes.DATA / "static", policy=scenes.POLICY) for a in argv]
    if "--policy" not in argv:
        argv += ["--policy", str(scenes.POLICY)]
    assert main([*argv, "--out", str(tmp_path / "o.npz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error:") and match in err[-1]


@pytest.mark.parametrize(
    "argv",
    [
        ["--pursuers", "a,b", "--evader", "2"],
        ["--pursuers", "0,1", "--evader", "1"],
        ["--pursuers", "0,1", "--evader", "2", "--no-boundary", "--arena-radius", "5"],
        ["--pursuers", "0,1", "--evader", "2", "--arena-center", "1"],
        ["--pursuers", "0,1", "--evader", "2", "--fusion", "magic"],
    ],
)
def test_cli_bad_flags_exit_2(argv, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main([str(scenes.DATA / "static"), *argv, "--out", str(tmp_path / "o.npz")])
    assert exc.value.code == 2 and "error:" in capsys.readouterr().err


def test_cli_subprocess_has_no_traceback(tmp_path):
    cmd = [sys.executable, "-m", "psto_mj.sim2real.replay", str(scenes.DATA / "static"), "--pursuers", "0,1"]
    cmd += ["--evader", "9", "--policy", str(scenes.POLICY), "--out", str(tmp_path / "o.npz")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("error: ")


def test_bless_names_what_changed():
    gold = bless.load(bless.golden_path("drops"))
    assert bless.differences(gold, gold) == []
    new = {k: v.copy() for k, v in gold.items()}
    new["psto"][5:7, 0, 1, 2, 3] += 0.5
    new["valid"][3, 1] = False
    lines = bless.differences(new, gold)
    assert len(lines) == 2
    assert lines[0].startswith("psto: max |diff| 0.5 in 2 entries of 2 frames (5..6)")
    assert lines[1].startswith("valid: 1 entries flipped")


def test_a_separated_input_policy_replays_on_the_intent_vector_and_a_privileged_one_is_refused():
    from psto_mj.policies.learned import DEFAULT_BASELINE_CFGS, LearnedPolicy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        separated = LearnedPolicy.untrained(1, actor_cfg=DEFAULT_BASELINE_CFGS["separated"])
        out = replay_log(scenes.DATA / "static", [0, 1], 2, separated, boundary=None)
        assert out.valid.any() and np.isfinite(out.action[out.valid]).all()
        for kind in ("reactive", "open"):
            with pytest.raises(ValueError, match="privileged global_state"):
                replay_log(
                    scenes.DATA / "static",
                    [0, 1],
                    2,
                    LearnedPolicy.untrained(0, actor_cfg=DEFAULT_BASELINE_CFGS[kind]),
                )


def test_a_full_speed_policy_flies_its_directions_at_the_limit_and_records_its_own_action():
    """``command`` is what the drone would fly: the action at the speed limit for a policy whose
    file says full speed, the action itself (clipped) otherwise; ``action`` stays the network's."""
    from psto_mj.policies.learned import LearnedPolicy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = {
            full: replay_log(scenes.DATA / "delays", [0, 1], 2, LearnedPolicy(full_speed=full))
            for full in (False, True)
        }  # the shipped student: it chases (the fixed policy of the goldens barely moves)
    vp = LearnedPolicy().max_speed
    mean, full = runs[False], runs[True]
    ok = mean.valid & full.valid
    first = np.argmax(ok.all(axis=1))  # before any command feeds back through the proprioception
    np.testing.assert_allclose(full.action[first], mean.action[first], atol=1e-6)
    speed = np.linalg.norm(full.action[ok], axis=-1)
    moving = speed > 0.1 * vp
    assert moving.sum() > 10 and (speed[moving] < vp - 0.05).any()  # the network alone is slower
    np.testing.assert_allclose(np.linalg.norm(full.command[ok], axis=-1)[moving], vp, rtol=1e-9)
    cos = np.sum(full.command[ok] * full.action[ok], axis=-1) / np.maximum(
        np.linalg.norm(full.command[ok], axis=-1) * speed, 1e-12
    )
    np.testing.assert_allclose(cos[moving], 1.0, atol=1e-9)
    assert np.linalg.norm(mean.command[mean.valid], axis=-1).max() <= vp + 1e-9
    assert not np.allclose(mean.command[ok], full.command[ok])


def test_the_shipped_policy_replays_the_average_of_its_network_and_its_reflection():
    """``--policy psto`` (and ``psto+sym``): each recorded action is the reflection average of the
    shipped network on the recorded PSTO and proprioception; ``psto+plain`` replays the network."""
    from psto_mj.perception.reflection import reflect_commands, reflect_proprio, reflect_psto

    sym, plain = load_policy(None), load_policy("psto+plain")
    assert sym.symmetric and load_policy("psto+sym").symmetric and not plain.symmetric and sym.full_speed
    assert load_policy("psto").path == sym.path == plain.path
    with pytest.raises(ValueError, match=r"psto\+sym\+plain: \+sym and \+plain set the same thing"):
        load_policy("psto+sym+plain")
    out = replay_log(scenes.DATA / "delays", [0, 1], 2, sym)
    ok = out.valid.all(axis=1)
    psto, proprio = out.psto[ok].reshape(-1, *CFG.shape), out.proprio[ok].reshape(-1, 12)
    mine = plain.act_arrays(psto, proprio)
    mirrored = reflect_commands(plain.act_arrays(reflect_psto(psto, CFG), reflect_proprio(proprio)))
    np.testing.assert_allclose(out.action[ok].reshape(-1, 2), 0.5 * (mine + mirrored), atol=1e-5)
    assert np.abs(mine - mirrored).max() > 1e-3
    np.testing.assert_allclose(out.command[ok], sym.flown(out.action[ok], sym.max_speed), atol=1e-9)
    alone = replay_log(scenes.DATA / "delays", [0, 1], 2, plain)  # its own previous actions
    psto, proprio = alone.psto[ok].reshape(-1, *CFG.shape), alone.proprio[ok].reshape(-1, 12)
    np.testing.assert_allclose(alone.action[ok].reshape(-1, 2), plain.act_arrays(psto, proprio), atol=1e-5)
    assert np.abs(alone.action[ok].reshape(-1, 2) - sym.act_arrays(psto, proprio)).max() > 1e-3
