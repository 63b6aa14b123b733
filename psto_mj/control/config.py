"""Configuration of the cascaded flight controllers: the nominal airframe and the gains.

:func:`pack_params` flattens both into the one float64 vector the compiled cascade
(:mod:`psto_mj.control.kernel`) reads; its order is the kernel's index map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from psto_mj.models.constants import LINEAR_DRAG, airframe
from psto_mj.validation import check_choice, check_positive, check_real, check_vector

GRAVITY = 9.81
YAW_MODES = ("hold", "velocity")


@dataclass(frozen=True)
class AirframeParams:
    """What the controller believes about the airframe: by default the nominal values read from
    the compiled ``quadrotor.xml`` (:func:`psto_mj.models.constants.airframe`).

    Domain randomisation changes the simulated airframe, never these: the integrators
    absorb the mismatch, as on a real drone.
    """

    mass: float = field(default_factory=lambda: airframe().mass)
    """kg (Skydio X2 of MuJoCo Menagerie)."""
    inertia: tuple[float, float, float] = field(default_factory=lambda: airframe().inertia)
    """Principal moments, kg m^2."""
    arm_x: float = field(default_factory=lambda: airframe().arm_x)
    """Rotor distance from the centre along body x, m."""
    arm_y: float = field(default_factory=lambda: airframe().arm_y)
    """Rotor distance from the centre along body y, m."""
    yaw_coeff: float = field(default_factory=lambda: airframe().yaw_coeff)
    """Yaw reaction torque per newton of thrust, m."""
    max_rotor_thrust: float = field(default_factory=lambda: airframe().max_rotor_thrust)
    """Per rotor, N."""
    linear_drag: float = LINEAR_DRAG
    """Translational drag, N s/m (feed-forward only)."""

    def __post_init__(self) -> None:
        o = "AirframeParams"
        check_positive(o, *((n, getattr(self, n)) for n in ("mass", "arm_x", "arm_y", "yaw_coeff")))
        check_positive(o, ("max_rotor_thrust", self.max_rotor_thrust))
        check_vector(o, "inertia", self.inertia, 3, positive=True)
        check_real(o, "linear_drag", self.linear_drag, 0.0)


@dataclass(frozen=True)
class ControllerConfig:
    """Gains and limits of the cascade. Defaults are tuned for :class:`AirframeParams` at 200 Hz.

    Loop bandwidths are separated by about 3x from the inside out: rate loop ~20 rad/s (below
    the 33 rad/s motor pole; damping ~0.65 with the 30 ms lag), attitude ~7 rad/s, velocity
    ~2 rad/s. With these, a 0.8 m/s step reaches 0.7 m/s in ~0.7 s with ~5 % overshoot
    (tests/test_controllers.py measures it on the MuJoCo airframe).
    """

    kv_xy: float = 2.2
    """Horizontal velocity P gain, 1/s."""
    ki_xy: float = 0.3
    """Horizontal velocity I gain, 1/s^2."""
    i_limit_xy: float = 1.5
    """Clamp on the horizontal integral term, m/s^2."""
    kp_z: float = 8.0
    """Altitude P gain, 1/s^2 (stiff: randomised airframes start up to 20 % off in thrust-to-weight,
    and the altitude integral needs ~1 s to absorb that)."""
    kd_z: float = 5.5
    """Altitude D gain (on vertical speed), 1/s."""
    ki_z: float = 4.0
    """Altitude I gain, 1/s^3."""
    i_limit_z: float = 3.0
    """Clamp on the altitude integral term, m/s^2."""
    max_accel_xy: float = 4.0
    """Horizontal acceleration limit, m/s^2."""
    max_climb_accel: float = 4.0
    """Vertical acceleration limit (either sign), m/s^2."""
    max_tilt_deg: float = 25.0
    """Tilt limit of the thrust vector, degrees."""
    k_att: tuple[float, float, float] = (7.0, 7.0, 3.0)
    """Attitude P gains (roll, pitch, yaw), rad/s per rad."""
    max_rate: tuple[float, float, float] = (4.0, 4.0, 2.0)
    """Body-rate setpoint limits, rad/s."""
    k_rate: tuple[float, float, float] = (20.0, 20.0, 8.0)
    """Rate-loop P gains, 1/s (angular acceleration per rad/s of error)."""
    ki_rate: tuple[float, float, float] = (4.0, 4.0, 2.0)
    """Rate-loop I gains, 1/s^2."""
    i_limit_rate: float = 5.0
    """Clamp on each rate integral term, rad/s^2."""
    yaw_mode: str = "hold"
    """``hold``: keep the yaw set at reset; ``velocity``: face the commanded velocity."""

    def __post_init__(self) -> None:
        o = "ControllerConfig"
        scalars = ("kv_xy", "kp_z", "kd_z", "max_accel_xy", "max_climb_accel", "i_limit_rate")
        check_positive(o, *((name, getattr(self, name)) for name in scalars))
        for name in ("ki_xy", "ki_z", "i_limit_xy", "i_limit_z"):
            check_real(o, name, getattr(self, name), 0.0)
        check_real(o, "max_tilt_deg", self.max_tilt_deg, 0.0, 80.0, lo_open=True, hi_open=True)
        for name in ("k_att", "max_rate", "k_rate"):
            check_vector(o, name, getattr(self, name), 3, positive=True)
        check_vector(o, "ki_rate", self.ki_rate, 3, nonnegative=True)
        check_choice(o, "yaw_mode", self.yaw_mode, YAW_MODES)


def pack_params(air: AirframeParams, cfg: ControllerConfig) -> np.ndarray:
    """Flatten gains and airframe into one float64 vector for the kernel (index map in kernel.cascade)."""
    return np.array(
        [
            air.mass,
            *air.inertia,
            air.arm_x,
            air.arm_y,
            air.yaw_coeff,
            air.max_rotor_thrust,
            air.linear_drag,
            GRAVITY,
            cfg.kv_xy,
            cfg.ki_xy,
            cfg.i_limit_xy,
            cfg.kp_z,
            cfg.kd_z,
            cfg.ki_z,
            cfg.i_limit_z,
            cfg.max_accel_xy,
            cfg.max_climb_accel,
            math.tan(math.radians(cfg.max_tilt_deg)),
            *cfg.k_att,
            *cfg.max_rate,
            *cfg.k_rate,
            *cfg.ki_rate,
            cfg.i_limit_rate,
            1.0 if cfg.yaw_mode == "velocity" else 0.0,
        ],
        dtype=np.float64,
    )
