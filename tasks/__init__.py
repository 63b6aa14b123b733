"""Composer tasks of psto_mj and their entry point :func:`make_env`."""

from __future__ import annotations

from typing import Any

from dm_control import composer

from psto_mj.tasks.config import TaskConfig, apply_overrides


def make_config(
    num_pursuers: int = 2, num_obstacles: int = 3, evader_speed: float = 1.0, **overrides: Any
) -> TaskConfig:
    """A validated :class:`TaskConfig`; ``overrides`` are TaskConfig fields, nested as dicts or
    dotted names (``reward={"w_time": 0.1}``, ``**{"lidar.noise": False}``)."""
    base = TaskConfig(num_pursuers=num_pursuers, num_obstacles=num_obstacles, evader_speed=evader_speed)
    return apply_overrides(base, overrides) if overrides else base


def make_env(
    num_pursuers: int = 2,
    num_obstacles: int = 3,
    evader_speed: float = 1.0,
    seed: int | None = 0,
    config: TaskConfig | None = None,
    **overrides: Any,
) -> composer.Environment:
    """The pursuit task as a ``composer.Environment``.

    Args:
        num_pursuers: team size, 1..4.
        num_obstacles: box obstacles per episode, 0..9.
        evader_speed: m/s, 0..2.5.
        seed: seeds every episode the environment will produce (same seed, same episodes).
        config: a full :class:`TaskConfig` instead of the three arguments above.
        **overrides: further TaskConfig fields (see :func:`make_config`).

    The action is a (num_pursuers, 2) array of body-frame planar velocity commands in m/s;
    ``env.task.outcome`` tells how an episode ended.
    """
    from psto_mj.tasks.environment import PursuitEnvironment
    from psto_mj.tasks.pursuit import PursuitTask

    if config is None:
        config = make_config(num_pursuers, num_obstacles, evader_speed, **overrides)
    elif overrides:
        config = apply_overrides(config, overrides)
    task = PursuitTask(config)
    return PursuitEnvironment(
        task,
        time_limit=float("inf"),  # the task ends episodes itself, with the outcome "timeout"
        random_state=seed,
        strip_singleton_obs_buffer_dim=True,
        raise_exception_on_physics_error=False,
        recompile_mjcf_every_episode=False,  # obstacles move in initialize_episode instead
        legacy_step=False,  # the task forwards kinematics itself after each control step
    )


__all__ = ["TaskConfig", "make_config", "make_env"]
