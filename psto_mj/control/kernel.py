"""The compiled cascade: one numba kernel for every drone and every physics substep.

:func:`cascade` maps states and setpoints to rotor thrusts (the stages are described in
:mod:`psto_mj.control.controllers`); :func:`flight_step` wraps it for MuJoCo's flat ``qpos`` /
``qvel`` / ``ctrl`` arrays so compiled loops (:mod:`psto_mj.tasks.flight_loop`) call it with no
Python in between. Parameters arrive packed by :func:`psto_mj.control.config.pack_params`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np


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
def cascade(pos, quat, vel, omega, v_ref, z_ref, yaw_ref, prm, int_v, int_w, dt, thrust_out, sat_out) -> None:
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


class KernelState(NamedTuple):
    """What the compiled flight step reads and writes for every drone: MuJoCo addresses,
    setpoints, packed gains, integrators and scratch arrays (views of the controller's own
    arrays, so the Python side sees every update)."""

    qpos_adr: np.ndarray
    qvel_adr: np.ndarray
    ctrl_adr: np.ndarray
    v_ref: np.ndarray
    z_ref: np.ndarray
    yaw_ref: np.ndarray
    params: np.ndarray
    int_v: np.ndarray
    int_w: np.ndarray
    dt: float
    pos: np.ndarray
    quat: np.ndarray
    vel: np.ndarray
    omega: np.ndarray
    thrust: np.ndarray
    saturated: np.ndarray


@numba.njit(cache=True)
def flight_step(qpos, qvel, ctrl, state) -> None:
    """Read free-joint states out of MuJoCo's flat arrays, run the cascade, write ``ctrl``.

    ``state`` is :attr:`CascadedController.kernel_state`. A numba function, so that compiled
    loops (:mod:`psto_mj.tasks.flight_loop`) call it without Python in between."""
    s = state
    for i in range(s.qpos_adr.shape[0]):
        a, b = s.qpos_adr[i], s.qvel_adr[i]
        for k in range(3):
            s.pos[i, k] = qpos[a + k]
            s.vel[i, k] = qvel[b + k]  # free joint: linear velocity in the world frame
            s.omega[i, k] = qvel[b + 3 + k]  # angular velocity in the body frame
        for k in range(4):
            s.quat[i, k] = qpos[a + 3 + k]
    cascade(
        s.pos, s.quat, s.vel, s.omega, s.v_ref, s.z_ref, s.yaw_ref, s.params, s.int_v, s.int_w, s.dt,
        s.thrust, s.saturated,
    )  # fmt: skip
    for i in range(s.ctrl_adr.shape[0]):
        for k in range(4):
            ctrl[s.ctrl_adr[i] + k] = s.thrust[i, k]
