"""Command-line pieces shared by render, evaluate and the recorder: flags and clear errors."""

from __future__ import annotations

import argparse
from typing import NoReturn


def fail(parser: argparse.ArgumentParser, message: str) -> NoReturn:
    """Print ``message`` as a usage error (no traceback) and exit with status 2."""
    parser.error(message)


def add_env_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags that pick a controller and an episode's conditions."""
    from psto_mj.policies import controller_help

    parser.add_argument("--controller", default="janosov", help=controller_help() + " (default: janosov)")
    parser.add_argument("--pursuers", type=int, default=2, help="team size, 1..4 (default: 2)")
    parser.add_argument("--obstacles", type=int, default=3, help="box obstacles, 0..9 (default: 3)")
    parser.add_argument(
        "--evader-speed", type=float, default=1.0, help="evader speed in m/s, 0..2.5 (default: 1.0)"
    )


def env_from_args(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """Build (env, controller) from parsed flags; invalid values exit with a message naming them."""
    from psto_mj.policies import make_controller
    from psto_mj.tasks import make_config, make_env

    flags = {"num_pursuers": "--pursuers", "num_obstacles": "--obstacles", "evader_speed": "--evader-speed"}
    try:
        config = make_config(args.pursuers, args.obstacles, args.evader_speed)
    except ValueError as err:
        text = str(err)
        flag = next((f for k, f in flags.items() if f"TaskConfig.{k} " in text), None)
        fail(parser, f"{flag}: {text}" if flag else text)
    try:
        controller = make_controller(args.controller)
    except (ValueError, FileNotFoundError) as err:
        fail(parser, f"--controller: {err}")
    return make_env(config=config, seed=getattr(args, "seed", 0)), controller
