"""The shared flags of the one-episode tools (render, the recorder): a controller flies in its
own task there, as the evaluation flies it."""

from __future__ import annotations

import pytest

from psto_mj.cli import controller_config, env_from_args, episode_parser
from psto_mj.control.guard import GuardConfig
from psto_mj.policies import make_controller


def _args(*argv: str):
    parser = episode_parser("test", "test")
    return parser, parser.parse_args(["--pursuers", "2", "--obstacles", "3", "--evader-speed", "1.2", *argv])


def test_the_shipped_policy_flies_behind_its_guard_and_the_1v1_ablation_alone():
    guard = make_controller("psto").task_overrides["guard"]
    assert guard["enabled"]
    for name in ("psto", "psto+plain"):
        env, controller = env_from_args(*_args("--controller", name))
        assert env.task.config.guard == GuardConfig(**guard) and env.task.config.num_pursuers == 2
    env, _ = env_from_args(*_args("--controller", "psto-1v1"))
    assert env.task.config.num_pursuers == 1
    env, _ = env_from_args(*_args("--controller", "janosov"))
    assert not env.task.config.guard.enabled  # a heuristic has no task of its own


def test_the_recorders_overrides_go_on_top_of_the_controllers_task():
    parser, args = _args("--controller", "psto")
    config = controller_config(
        parser, args, make_controller("psto"), **{"link.enabled": False, "guard.margin": 0.3}
    )
    assert not config.link.enabled and config.guard.enabled and config.guard.margin == 0.3


def test_a_bad_team_size_still_names_its_flag(capsys):
    with pytest.raises(SystemExit) as err:
        env_from_args(*_args("--controller", "janosov", "--pursuers", "7"))
    assert err.value.code == 2 and "--pursuers" in capsys.readouterr().err


def test_override_flags_go_on_top_of_the_tools_own_overrides():
    parser, args = _args(
        "--controller", "psto", "--override", "link.enabled=true", "--override", "evader.brake=true"
    )
    config = controller_config(parser, args, make_controller("psto"), **{"link.enabled": False})
    assert config.link.enabled and config.evader.brake and config.guard.enabled


def test_a_bad_value_a_tool_flag_set_is_not_blamed_on_override(tmp_path, capsys):
    from psto_mj.sim2real.recorder import main as record

    with pytest.raises(SystemExit) as err:
        record(["--controller", "apf", "--steps", "0", "--out", str(tmp_path / "log")])
    error = capsys.readouterr().err.splitlines()[-1]  # the usage line above it lists every flag
    assert err.value.code == 2 and error.endswith(
        "error: TaskConfig.episode_steps must be an integer in [1, 100000], got 0"
    )
    with pytest.raises(SystemExit):
        record(["--controller", "apf", "--override", "episode_steps=0", "--out", str(tmp_path / "log")])
    assert "--override: TaskConfig.episode_steps must be" in capsys.readouterr().err
