"""Command-line pieces shared by every ``python -m psto_mj...`` tool: flags and clear errors.

- :func:`fail`: a usage error, exit status 2, no traceback;
- :func:`parse_assignments`: ``KEY=VALUE`` flags (``--set``, ``--override``), values as JSON;
- :func:`parse_list`: comma-separated values (``--speeds``, ``--team-sizes``);
- :func:`flag_error`: a config error re-worded to name the flag that set the bad field;
- :func:`episode_parser`, :func:`add_env_arguments`, :func:`env_from_args` (with
  :func:`controller_from_args` and :func:`controller_config`): the flags that pick a controller
  and an episode's conditions, and the world it flies in, its own task included (render, the
  recorder).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable, Mapping
from typing import Any, NoReturn


def fail(parser: argparse.ArgumentParser, message: str) -> NoReturn:
    """Print ``message`` as a usage error (no traceback) and exit with status 2."""
    parser.error(message)


def add_override_flag(parser: Any, help: str) -> None:
    """The repeatable ``--override KEY=VALUE`` flag (TaskConfig fields), read by
    :func:`parse_assignments`; ``parser`` may be an argument group."""
    parser.add_argument("--override", action="append", default=[], metavar="KEY=VALUE", help=help)


def parse_value(text: str) -> Any:
    """A flag value as JSON (numbers, booleans, lists, objects), else the bare string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text  # a bare word, e.g. schedule=fixed or predictor=lstm


def parse_assignments(items: Iterable[str], flag: str, keys: Iterable[str] | None = None) -> dict[str, Any]:
    """``["key=value", ...]`` as a dict (values by :func:`parse_value`).

    Raises ``ValueError`` naming ``flag`` for an item without ``=`` or, when ``keys`` is given,
    with a key outside it (the message lists the allowed keys).
    """
    allowed = sorted(keys) if keys is not None else None
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"{flag} {item!r}: expected KEY=VALUE")
        if allowed is not None and key not in allowed:
            raise ValueError(f"{flag} {item!r}: expected KEY=VALUE with KEY one of {', '.join(allowed)}")
        out[key] = parse_value(text.strip())
    return out


def parse_list(parser: argparse.ArgumentParser, flag: str, text: str, kind: type, allowed: str) -> list:
    """Sorted unique values of a comma list; an empty or malformed one is a usage error."""
    items = [t.strip() for t in text.split(",")]
    if any(not t for t in items):
        fail(parser, f"{flag}: empty list or empty item in {text!r}; give comma-separated {allowed}")
    values = []
    for t in items:
        try:
            values.append(kind(t))
        except ValueError:
            fail(
                parser, f"{flag}: {t!r} is not {'an integer' if kind is int else 'a number'}; give {allowed}"
            )
    return sorted(set(values))


def flag_error(err: Exception, owner: str, flags: Mapping[str, str], default: str | None = None) -> str:
    """``err``'s message prefixed with the flag that set the field it names.

    ``flags`` maps ``owner``'s field names to flags; config errors read
    ``"<owner>.<field> must be ..."`` (:mod:`psto_mj.validation`).
    """
    text = str(err)
    flag = next((f for field, f in flags.items() if f"{owner}.{field} " in text), default)
    return f"{flag}: {text}" if flag else text


def add_env_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags that pick a controller and an episode's conditions."""
    from psto_mj.policies import controller_help

    parser.add_argument("--controller", default="janosov", help=controller_help() + " (default: janosov)")
    parser.add_argument("--pursuers", type=int, default=2, help="team size, 1..4 (default: 2)")
    parser.add_argument("--obstacles", type=int, default=3, help="box obstacles, 0..9 (default: 3)")
    parser.add_argument(
        "--evader-speed", type=float, default=1.0, help="evader speed in m/s, 0..2.5 (default: 1.0)"
    )


def episode_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """A parser with the flags of one seeded episode (controller, team, obstacles, evader speed,
    ``--seed``), for the tools that run one (render, the recorder); callers add their outputs."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_env_arguments(parser)
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    add_override_flag(
        parser,
        "TaskConfig field, repeatable, as psto_mj.evaluate takes it (e.g. evader.brake=true, the "
        "evaluation's braking evader at 2.0 m/s)",
    )
    return parser


def measurement_parser(prog: str, doc: str, episodes: int) -> argparse.ArgumentParser:
    """A parser for a measurement over the evaluation's episodes (``doc`` as its help): the
    controller and conditions, ``--episodes`` and ``--seed`` (the evaluation's)."""
    parser = argparse.ArgumentParser(
        prog=prog, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_env_arguments(parser)
    parser.add_argument("--episodes", type=int, default=episodes, help=f"episodes (default: {episodes})")
    parser.add_argument("--seed", type=int, default=0, help="the evaluation's --seed (default: 0)")
    return parser


ENV_FLAGS = {"num_pursuers": "--pursuers", "num_obstacles": "--obstacles", "evader_speed": "--evader-speed"}
"""TaskConfig fields set by :func:`add_env_arguments`' flags."""


def env_from_args(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """Build (env, controller) from parsed flags; invalid values exit with a message naming them.
    The controller flies in its own task, as the evaluation flies it (:func:`controller_config`)."""
    from psto_mj.tasks import make_env

    controller = controller_from_args(parser, args)
    config = controller_config(parser, args, controller)
    return make_env(config=config, seed=getattr(args, "seed", 0)), controller


def controller_from_args(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """The controller ``--controller`` names; a bad name or file exits with one line."""
    from psto_mj.policies import make_controller

    try:
        return make_controller(args.controller)
    except (ValueError, FileNotFoundError) as err:
        fail(parser, f"--controller: {err}")


def controller_config(parser: argparse.ArgumentParser, args: argparse.Namespace, controller, **overrides):
    """The TaskConfig of ``add_env_arguments``' flags with ``controller``'s own task (its PSTO
    grid, its collision guard, the 1-vs-1 ablation's one pursuer), ``overrides`` on top and the
    ``--override`` flags (where the parser has them) on top of those."""
    from psto_mj.policies.base import flight_config, flight_task

    try:
        user = {**overrides, **parse_assignments(getattr(args, "override", []), "--override")}
    except ValueError as err:
        fail(parser, str(err))
    try:
        return flight_config(flight_task(controller, user), args.pursuers, args.obstacles, args.evader_speed)
    except ValueError as err:  # a field no flag names came from --override, if any was given
        given = bool(getattr(args, "override", None))
        fail(parser, flag_error(err, "TaskConfig", ENV_FLAGS, "--override" if given else None))
