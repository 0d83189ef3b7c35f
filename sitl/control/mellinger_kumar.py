"""Position and attitude control of Mellinger & Kumar (ICRA 2011), the basis of PX4's
multicopter position and attitude controllers (§4.2.3), written for NED/FRD.

Position: ``a_des = a_ref − K_p e_p − K_i ∫e_p − K_v e_v`` and the desired thrust vector
``F_des = m (a_des − g e_3)`` (NED: gravity is +z, so F_des points up in hover). The desired body
z axis is ``b3_d = −F_des/|F_des|``, limited to ``max_tilt`` from the vertical, and the
collective thrust is the projection ``T = −F_des · b3`` on the current body z axis.
Attitude: with ``R_d = [b1_d b2_d b3_d]`` from b3_d and the heading setpoint,
``e_R = ½ vee(R_dᵀR − RᵀR_d)``, ``e_ω = ω − RᵀR_d ω_d`` and
``M = I(−K_R e_R − K_ω e_ω) + ω × Iω`` (gains per unit inertia).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.rotations import cross3, rotation_matrix


@dataclass
class MellingerKumarGains:
    kp: np.ndarray  # (3,) 1/s²
    kv: np.ndarray  # (3,) 1/s
    ki: np.ndarray  # (3,) 1/s³
    kr: np.ndarray  # (3,) 1/s²
    kw: np.ndarray  # (3,) 1/s
    max_tilt: float  # rad
    integral_limit: float  # m·s


def _vee(m: np.ndarray) -> np.ndarray:
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


class MellingerKumar:
    """Position (NED) and heading setpoint to collective thrust (N) and body moment (N·m)."""

    def __init__(
        self, gains: MellingerKumarGains, mass: float, inertia: np.ndarray, gravity: float
    ):
        self.k = gains
        self.mass = mass
        self.inertia = inertia
        self.gravity = gravity
        self.integral = np.zeros(3)

    def desired_attitude(self, b3_d: np.ndarray, yaw_sp: float) -> np.ndarray:
        c = np.array([math.cos(yaw_sp), math.sin(yaw_sp), 0.0])
        b2 = cross3(b3_d, c)
        n = math.hypot(*b2)
        b2 = b2 / n if n > 1e-9 else np.array([-math.sin(yaw_sp), math.cos(yaw_sp), 0.0])
        b1 = cross3(b2, b3_d)
        return np.array((b1, b2, b3_d)).T  # columns b1, b2, b3_d

    def update(self, pos_sp, yaw_sp, pos, vel, q, rates, dt, vel_sp=None, acc_sp=None,
               acc_xy_max: float | None = None,
               acc_z_limits: tuple[float, float] | None = None):  # fmt: skip
        """Returns (thrust N, moment (3,) N·m FRD, R_d). ``acc_xy_max`` (m/s²) limits the
        horizontal part of a_des, as PX4's MPC_ACC_HOR_MAX does, and ``acc_z_limits`` = (up,
        down) (m/s²) its vertical part, as MPC_ACC_UP_MAX and MPC_ACC_DOWN_MAX (None: none)."""
        e_p = np.asarray(pos, dtype=float) - pos_sp
        e_v = np.asarray(vel, dtype=float) - (np.zeros(3) if vel_sp is None else vel_sp)
        lim = self.k.integral_limit
        # (np.minimum/np.maximum: np.clip costs several times more on a 3-vector)
        self.integral = np.minimum(lim, np.maximum(-lim, self.integral + e_p * dt))
        a_ref = np.zeros(3) if acc_sp is None else np.asarray(acc_sp, dtype=float)
        a_des = a_ref - self.k.kp * e_p - self.k.ki * self.integral - self.k.kv * e_v
        if acc_z_limits is not None:
            a_des[2] = min(acc_z_limits[1], max(-acc_z_limits[0], a_des[2]))  # NED: −z is up
        if acc_xy_max is not None:
            a_xy = math.hypot(a_des[0], a_des[1])
            if a_xy > acc_xy_max:
                a_des[:2] *= acc_xy_max / a_xy
        f_des = self.mass * (a_des - np.array([0.0, 0.0, self.gravity]))
        b3_d = -f_des / max(math.hypot(*f_des), 1e-9)
        # Tilt limit: keep b3_d within max_tilt of straight down (+z), as PX4's MPC_TILTMAX.
        tilt = math.acos(min(1.0, max(-1.0, b3_d[2])))
        if tilt > self.k.max_tilt:
            horiz = b3_d[:2] / max(math.hypot(*b3_d[:2]), 1e-12)
            b3_d = np.array([*(math.sin(self.k.max_tilt) * horiz), math.cos(self.k.max_tilt)])
        r = rotation_matrix(q)
        thrust = max(0.0, float(-f_des @ r[:, 2]))
        r_d = self.desired_attitude(b3_d, yaw_sp)
        return thrust, self.attitude_moment(r, rates, r_d), r_d

    def attitude_moment(self, r, rates, r_d=None, rates_sp=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Body moment (N·m, FRD) tracking attitude ``r_d`` (3×3, body→NED; None to track the
        body rates ``rates_sp`` alone, rad/s FRD) from the current ``r`` and ``rates``."""
        w = np.asarray(rates, dtype=float)
        e_w = w - (r.T @ r_d @ np.asarray(rates_sp) if r_d is not None else np.asarray(rates_sp))
        e_r = 0.5 * _vee(r_d.T @ r - r.T @ r_d) if r_d is not None else np.zeros(3)
        return self.inertia @ (-self.k.kr * e_r - self.k.kw * e_w) + cross3(w, self.inertia @ w)

    def reset(self) -> None:
        self.integral[:] = 0.0
