"""Cascaded flight controllers, vectorised over drones (pure numpy + numba, no MuJoCo).

The cascade is the one of a flight stack: planar velocity command (+ altitude hold, + yaw
mode) -> desired acceleration (PI velocity loop, PID altitude loop, drag feed-forward) ->
collective thrust and desired attitude (geometric controller of Lee, Leok & McClamroch,
CDC 2010) -> body-rate setpoint (P on the SO(3) attitude error) -> body torques (PI rate
loop with gyroscopic compensation) -> motor mixer with saturation priorities -> rotor
thrust commands. Integrators are clamped and frozen while the stage below saturates
(anti-windup).

It runs every physics substep. One numba kernel serves both the array API
(:meth:`CascadedController.compute`) and the simulator's fast path
(:meth:`CascadedController.step_mujoco_arrays`), which reads MuJoCo's ``qpos`` / ``qvel``
free-joint layout directly and writes ``ctrl`` in place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

GRAVITY = 9.81
YAW_MODES = ("hold", "velocity")


@dataclass(frozen=True)
class AirframeParams:
    """What the controller believes about the airframe (nominal values of ``quadrotor.xml``).

    Domain randomisation changes the simulated airframe, never these: the integrators
    absorb the mismatch, as on a real drone.
    """

    mass: float = 1.325
    """kg, Skydio X2 (MuJoCo Menagerie)."""
    inertia: tuple[float, float, float] = (0.0365, 0.0254, 0.0607)
    """Principal moments, kg m^2 (see ``models/quadrotor.xml``)."""
    arm_x: float = 0.14
    """Rotor distance from the centre along body x, m."""
    arm_y: float = 0.18
    """Rotor distance from the centre along body y, m."""
    yaw_coeff: float = 0.0201
    """Yaw reaction torque per newton of thrust, m."""
    max_rotor_thrust: float = 13.0
    """Per rotor, N."""
    linear_drag: float = 0.25
    """Translational drag, N s/m (feed-forward only)."""

    def __post_init__(self) -> None:
        for name in ("mass", "arm_x", "arm_y", "yaw_coeff", "max_rotor_thrust"):
            if not getattr(self, name) > 0:
                raise ValueError(f"AirframeParams.{name} must be > 0, got {getattr(self, name)!r}")
        if len(self.inertia) != 3 or min(self.inertia) <= 0:
            raise ValueError(f"AirframeParams.inertia must be three positive moments, got {self.inertia!r}")
        if self.linear_drag < 0:
            raise ValueError(f"AirframeParams.linear_drag must be >= 0, got {self.linear_drag!r}")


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
        scalars = ("kv_xy", "kp_z", "kd_z", "max_accel_xy", "max_climb_accel", "i_limit_rate")
        for name in scalars:
            if not getattr(self, name) > 0:
                raise ValueError(f"ControllerConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("ki_xy", "ki_z", "i_limit_xy", "i_limit_z"):
            if getattr(self, name) < 0:
                raise ValueError(f"ControllerConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 < self.max_tilt_deg < 80:
            raise ValueError(f"ControllerConfig.max_tilt_deg must be in (0, 80), got {self.max_tilt_deg!r}")
        for name in ("k_att", "max_rate", "k_rate", "ki_rate"):
            value = getattr(self, name)
            if len(value) != 3 or min(value) < 0 or (name != "ki_rate" and min(value) <= 0):
                raise ValueError(f"ControllerConfig.{name} must be three positive numbers, got {value!r}")
        if self.yaw_mode not in YAW_MODES:
            raise ValueError(f"ControllerConfig.yaw_mode must be one of {YAW_MODES}, got {self.yaw_mode!r}")


# Rotor order fl, fr, rl, rr (as in quadrotor.xml): signs of x, y and of the yaw torque.
ROTOR_SX = np.array([1.0, 1.0, -1.0, -1.0])
ROTOR_SY = np.array([1.0, -1.0, 1.0, -1.0])
ROTOR_SYAW = np.array([-1.0, 1.0, 1.0, -1.0])


def _pack_params(air: AirframeParams, cfg: ControllerConfig) -> np.ndarray:
    """Flatten gains and airframe into one float64 vector for the kernel (index map in _kernel)."""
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


@numba.njit(cache=True, fastmath=False)
def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@numba.njit(cache=True)
def _mat_to_quat(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = r00 + r11 + r22
    if tr > max(r00, r11, r22):
        s = 2.0 * math.sqrt(1.0 + tr)
        return 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    if r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        return (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    if r11 >= r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        return (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
    return (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s


@numba.njit(cache=True)
def _kernel(pos, quat, vel, omega, v_ref, z_ref, yaw_ref, prm, int_v, int_w, dt, thrust_out, sat_out) -> None:
    """One cascade update for every drone. Arrays are (N, .); writes thrust_out (N, 4)."""
    m, jx, jy, jz = prm[0], prm[1], prm[2], prm[3]
    lx, ly, cyaw, fmax, drag, g = prm[4], prm[5], prm[6], prm[7], prm[8], prm[9]
    kv, kiv, ilv, kpz, kdz, kiz, ilz = prm[10], prm[11], prm[12], prm[13], prm[14], prm[15], prm[16]
    amax, azmax, tan_tilt = prm[17], prm[18], prm[19]
    katt = prm[20:23]
    wmax = prm[23:26]
    krate = prm[26:29]
    kirate = prm[29:32]
    ilw = prm[32]
    yaw_follow = prm[33] > 0.5
    for i in range(pos.shape[0]):
        qw, qx, qy, qz = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        qn = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / qn, qx / qn, qy / qn, qz / qn
        # Third column of R (the body z axis in the world): the collective thrust projects on it.
        r02 = 2 * (qx * qz + qw * qy)
        r12 = 2 * (qy * qz - qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)

        # --- velocity and altitude loops -> desired acceleration (world frame)
        ex = v_ref[i, 0] - vel[i, 0]
        ey = v_ref[i, 1] - vel[i, 1]
        ez = z_ref[i] - pos[i, 2]
        ax = kv * ex + int_v[i, 0] + drag / m * v_ref[i, 0]
        ay = kv * ey + int_v[i, 1] + drag / m * v_ref[i, 1]
        az = kpz * ez - kdz * vel[i, 2] + int_v[i, 2]
        sat_xy = False
        ah = math.sqrt(ax * ax + ay * ay)
        if ah > amax:
            ax, ay = ax * amax / ah, ay * amax / ah
            sat_xy = True
        sat_z = az > azmax or az < -azmax
        az = _clamp(az, -azmax, azmax)
        fx, fy, fz = m * ax, m * ay, m * (az + g)
        fz = max(fz, 0.1 * m * g)  # never ask for a thrust vector pointing down
        fh = math.sqrt(fx * fx + fy * fy)
        if fh > tan_tilt * fz:
            fx, fy = fx * tan_tilt * fz / fh, fy * tan_tilt * fz / fh
            sat_xy = True

        # --- geometric attitude: b3 along the thrust vector, b1 from the yaw reference
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        b3x, b3y, b3z = fx / fn, fy / fn, fz / fn
        collective = fx * r02 + fy * r12 + fz * r22
        psi = yaw_ref[i]
        if yaw_follow and v_ref[i, 0] * v_ref[i, 0] + v_ref[i, 1] * v_ref[i, 1] > 0.01:
            psi = math.atan2(v_ref[i, 1], v_ref[i, 0])
            yaw_ref[i] = psi
        c1x, c1y = math.cos(psi), math.sin(psi)
        # b2 = unit(b3 x c1), c1 = (c1x, c1y, 0)
        b2x, b2y, b2z = -b3z * c1y, b3z * c1x, b3x * c1y - b3y * c1x
        b2n = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        b2x, b2y, b2z = b2x / b2n, b2y / b2n, b2z / b2n
        b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
        # Attitude error from the error quaternion q_e = conj(q_d) * q (body frame). Lee's
        # vee(Rd^T R - R^T Rd) / 2 vanishes at 180 degrees; 2 sign(w_e) vec(q_e) does not.
        dw, dx, dy, dz = _mat_to_quat(b1x, b2x, b3x, b1y, b2y, b3y, b1z, b2z, b3z)
        ew = dw * qw + dx * qx + dy * qy + dz * qz
        ex_ = dw * qx - dx * qw - dy * qz + dz * qy
        ey_ = dw * qy + dx * qz - dy * qw - dz * qx
        ez_ = dw * qz - dx * qy + dy * qx - dz * qw
        sgn = 1.0 if ew >= 0.0 else -1.0
        erx, ery, erz = 2.0 * sgn * ex_, 2.0 * sgn * ey_, 2.0 * sgn * ez_

        # --- attitude P -> rate setpoint -> rate PI -> torque
        wdx = _clamp(-katt[0] * erx, -wmax[0], wmax[0])
        wdy = _clamp(-katt[1] * ery, -wmax[1], wmax[1])
        wdz = _clamp(-katt[2] * erz, -wmax[2], wmax[2])
        wx, wy, wz = omega[i, 0], omega[i, 1], omega[i, 2]
        ewx, ewy, ewz = wdx - wx, wdy - wy, wdz - wz
        tx = jx * (krate[0] * ewx + int_w[i, 0]) + (jz - jy) * wy * wz
        ty = jy * (krate[1] * ewy + int_w[i, 1]) + (jx - jz) * wz * wx
        tz = jz * (krate[2] * ewz + int_w[i, 2]) + (jy - jx) * wx * wy

        # --- mixer (rotors fl, fr, rl, rr), priorities: roll/pitch > collective > yaw
        base = _clamp(collective, 0.0, 4.0 * fmax) / 4.0
        att = np.empty(4)
        yaw = np.empty(4)
        att[0] = tx / (4 * ly) - ty / (4 * lx)
        att[1] = -tx / (4 * ly) - ty / (4 * lx)
        att[2] = tx / (4 * ly) + ty / (4 * lx)
        att[3] = -tx / (4 * ly) + ty / (4 * lx)
        yaw[0] = -tz / (4 * cyaw)
        yaw[1] = tz / (4 * cyaw)
        yaw[2] = tz / (4 * cyaw)
        yaw[3] = -tz / (4 * cyaw)
        lo, hi = att.min(), att.max()
        sat_att = False
        if hi - lo > fmax:
            s = fmax / (hi - lo)
            for k in range(4):
                att[k] *= s
            lo, hi = lo * s, hi * s
            sat_att = True
        b_lo, b_hi = -lo, fmax - hi
        if base < b_lo or base > b_hi:
            sat_att = True
        base = _clamp(base, b_lo, b_hi)
        s_yaw = 1.0
        for k in range(4):
            room = base + att[k]
            if yaw[k] > 1e-12:
                s_yaw = min(s_yaw, (fmax - room) / yaw[k])
            elif yaw[k] < -1e-12:
                s_yaw = min(s_yaw, -room / yaw[k])
        s_yaw = max(s_yaw, 0.0)
        for k in range(4):
            thrust_out[i, k] = _clamp(base + att[k] + s_yaw * yaw[k], 0.0, fmax)

        # --- anti-windup: integrate only while the stage below is not saturated
        if not (sat_xy or sat_att):
            int_v[i, 0] = _clamp(int_v[i, 0] + kiv * ex * dt, -ilv, ilv)
            int_v[i, 1] = _clamp(int_v[i, 1] + kiv * ey * dt, -ilv, ilv)
        if not (sat_z or sat_att):
            int_v[i, 2] = _clamp(int_v[i, 2] + kiz * ez * dt, -ilz, ilz)
        if not sat_att:
            int_w[i, 0] = _clamp(int_w[i, 0] + kirate[0] * ewx * dt, -ilw, ilw)
            int_w[i, 1] = _clamp(int_w[i, 1] + kirate[1] * ewy * dt, -ilw, ilw)
        if s_yaw >= 1.0:
            int_w[i, 2] = _clamp(int_w[i, 2] + kirate[2] * ewz * dt, -ilw, ilw)
        sat_out[i] = sat_xy or sat_att or s_yaw < 1.0


@numba.njit(cache=True)
def _gather_step_scatter(qpos, qvel, ctrl, state) -> None:
    """Read free-joint states out of MuJoCo's flat arrays, run the cascade, write ctrl.

    ``state`` is :attr:`CascadedController.kernel_state` (addresses, setpoints, gains,
    integrators and scratch arrays)."""
    qadr, vadr, cadr, v_ref, z_ref, yaw_ref, prm, int_v, int_w, dt, pos, quat, vel, omega, thrust, sat = state
    for i in range(qadr.shape[0]):
        a, b = qadr[i], vadr[i]
        for k in range(3):
            pos[i, k] = qpos[a + k]
            vel[i, k] = qvel[b + k]  # free joint: linear velocity in the world frame
            omega[i, k] = qvel[b + 3 + k]  # angular velocity in the body frame
        for k in range(4):
            quat[i, k] = qpos[a + 3 + k]
    _kernel(pos, quat, vel, omega, v_ref, z_ref, yaw_ref, prm, int_v, int_w, dt, thrust, sat)
    for i in range(cadr.shape[0]):
        for k in range(4):
            ctrl[cadr[i] + k] = thrust[i, k]


class CascadedController:
    """The cascade for ``num_drones`` drones, with its integrator state and setpoints.

    Args:
        num_drones: number of airframes flown by this controller.
        dt: controller period (the physics timestep), s.
        airframe: nominal airframe model.
        config: gains and limits.
    """

    def __init__(
        self,
        num_drones: int,
        dt: float,
        airframe: AirframeParams | None = None,
        config: ControllerConfig | None = None,
    ) -> None:
        if num_drones < 1:
            raise ValueError(f"num_drones must be >= 1, got {num_drones}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.num_drones = num_drones
        self.dt = float(dt)
        self.airframe = airframe or AirframeParams()
        self.config = config or ControllerConfig()
        self._prm = _pack_params(self.airframe, self.config)
        n = num_drones
        self.v_ref = np.zeros((n, 2))
        self.z_ref = np.ones(n)
        self.yaw_ref = np.zeros(n)
        self.int_v = np.zeros((n, 3))
        self.int_w = np.zeros((n, 3))
        self.saturated = np.zeros(n, dtype=np.bool_)
        self._pos, self._quat = np.zeros((n, 3)), np.zeros((n, 4))
        self._vel, self._omega = np.zeros((n, 3)), np.zeros((n, 3))
        self._thrust = np.zeros((n, 4))
        self.kernel_state: tuple | None = None

    def reset(self, z_ref: np.ndarray | float, yaw_ref: np.ndarray | float = 0.0) -> None:
        """Clear integrators and set the altitude and yaw references."""
        self.int_v[:] = 0.0
        self.int_w[:] = 0.0
        self.v_ref[:] = 0.0
        self.z_ref[:] = z_ref
        self.yaw_ref[:] = yaw_ref

    def set_velocity(self, v_xy: np.ndarray, frame: str = "heading", drones: slice | None = None) -> None:
        """Set planar velocity commands (n, 2), m/s, for all drones or the ``drones`` slice.

        ``frame="heading"``: in each drone's heading frame (body x forward, y left, level; the
        yaw reference), which is what a body-frame velocity command means for a tilting
        airframe; ``frame="world"``: world x / y.
        """
        sel = drones if drones is not None else slice(None)
        yaw = self.yaw_ref[sel]
        v_xy = np.asarray(v_xy, dtype=np.float64).reshape(len(yaw), 2)
        if frame == "world":
            self.v_ref[sel] = v_xy
        elif frame == "heading":
            c, s = np.cos(yaw), np.sin(yaw)
            self.v_ref[sel, 0] = c * v_xy[:, 0] - s * v_xy[:, 1]
            self.v_ref[sel, 1] = s * v_xy[:, 0] + c * v_xy[:, 1]
        else:
            raise ValueError(f"frame must be 'heading' or 'world', got {frame!r}")

    def compute(self, pos: np.ndarray, quat: np.ndarray, vel: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Rotor thrusts (N, 4) in N from world position, quaternion (w, x, y, z), world
        velocity and body angular velocity (each (N, .)); advances the integrators by ``dt``."""
        n = self.num_drones
        args = [np.ascontiguousarray(a, dtype=np.float64).reshape(n, -1) for a in (pos, quat, vel, omega)]
        thrust = np.empty((n, 4))
        _kernel(
            *args,
            self.v_ref,
            self.z_ref,
            self.yaw_ref,
            self._prm,
            self.int_v,
            self.int_w,
            self.dt,
            thrust,
            self.saturated,
        )
        return thrust

    def bind_mujoco_layout(self, qpos_adr: np.ndarray, qvel_adr: np.ndarray, ctrl_adr: np.ndarray) -> None:
        """Remember where each drone's free joint and first rotor sit in qpos / qvel / ctrl."""
        n = self.num_drones
        qadr, vadr, cadr = (np.asarray(a, dtype=np.int64).reshape(n) for a in (qpos_adr, qvel_adr, ctrl_adr))
        self.kernel_state = (
            qadr,
            vadr,
            cadr,
            self.v_ref,
            self.z_ref,
            self.yaw_ref,
            self._prm,
            self.int_v,
            self.int_w,
            self.dt,
            self._pos,
            self._quat,
            self._vel,
            self._omega,
            self._thrust,
            self.saturated,
        )

    def step_mujoco_arrays(self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        """Fast path: read the states from MuJoCo's flat arrays and write rotor thrusts into ``ctrl``."""
        if self.kernel_state is None:
            raise RuntimeError("call bind_mujoco_layout() before step_mujoco_arrays()")
        _gather_step_scatter(qpos, qvel, ctrl, self.kernel_state)

    @property
    def hover_thrust(self) -> float:
        """Nominal per-rotor hover thrust, N."""
        return self.airframe.mass * GRAVITY / 4.0


def clip_speed(v: np.ndarray, max_speed: float) -> np.ndarray:
    """Scale planar velocity commands (..., 2) so that their norm is at most ``max_speed``.

    Non-finite commands become zero (a policy that outputs NaN hovers instead of diverging).
    """
    v = np.asarray(v, dtype=np.float64)
    v = np.where(np.isfinite(v), v, 0.0)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, max_speed / np.maximum(n, 1e-12))
