"""A multicopter attitude and rate controller in the form of PX4's (mc_att_control and
mc_rate_control), for the offboard setpoints a companion sends during a recovery.

Attitude (PX4's AttitudeControl, after Brescianini, Hehn & D'Andrea 2013): the error is taken on
quaternions, so it keeps its sense and its full size at any tilt, up to upside down.

1. *Reduced attitude*: the shortest rotation that turns the current thrust axis onto the desired
   one, q_red = rot(e_z → e_z,d) ⊗ q. When the two axes are opposite (no unique shortest
   rotation) the full desired attitude is used instead.
2. *Yaw weighting*: the full desired attitude q_d differs from q_red by a pure rotation about the
   desired thrust axis; only the share ``yaw_weight`` = P_yaw / P_roll,pitch of its angle is kept,
   so that roll and pitch are corrected first and yaw follows, as a multicopter's weak yaw
   authority requires.
3. q_e = q⁻¹ ⊗ q_d (canonical, w ≥ 0), e = 2 vec(q_e) = 2 sin(α/2) â: for a rotation α about â
   it grows to 2 at α = 180° (unlike ½ vee(R_dᵀR − RᵀR_d) = sin α â, which vanishes there).
4. ω_sp = P ∘ e (the yaw axis at the roll/pitch gain: the weight has already scaled its
   angle), plus the commanded yaw rate about the vertical, then each axis limited to
   ``max_rate``.

Rates (PX4's RateControl): angular acceleration = kp ∘ (ω_sp − ω) + ki ∘ ∫(ω_sp − ω) dt
− kd ∘ ω̇, times the inertia (our gains are per unit inertia, as the rest of sitl/control), the
integral limited to ±``integral_limit``. Frames: q body FRD → NED; rates FRD, rad/s; moments
N·m FRD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.rotations import cross3, quat_multiply, quat_rotate, quat_rotate_inv


@dataclass(frozen=True)
class Px4AttitudeGains:
    attitude_p: tuple[float, float, float]  # 1/s: MC_ROLL_P, MC_PITCH_P, MC_YAW_P
    max_rate: tuple[float, float, float]  # rad/s: MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX
    rate_p: tuple[float, float, float]  # 1/s (per unit inertia)
    rate_i: tuple[float, float, float]  # 1/s² (per unit inertia)
    rate_d: tuple[float, float, float]  # - (per unit inertia)
    integral_limit: float  # rad (∫ rate error dt)


def _conj(q) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_between(src, dst) -> np.ndarray:
    """The shortest rotation (w, x, y, z) turning direction ``src`` onto ``dst``; for opposite
    directions, a half turn about an axis normal to both."""
    a = np.asarray(src, dtype=float) / np.linalg.norm(src)
    b = np.asarray(dst, dtype=float) / np.linalg.norm(dst)
    c = float(a @ b)
    axis = cross3(a, b)  # np.cross's own formula, without its cost on 3-vectors
    if c < -1.0 + 1e-9:
        # any axis normal to a will do; pick the one from the smallest component of a
        k = int(np.argmin(np.abs(a)))
        e = np.zeros(3)
        e[k] = 1.0
        axis = cross3(a, e)
        axis /= np.linalg.norm(axis)
        return np.array([0.0, *axis])
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def attitude_rate_setpoint(q, q_d, gains: Px4AttitudeGains, yaw_rate_ff: float = 0.0):
    """Body-rate setpoint (rad/s, FRD) toward attitude ``q_d`` from ``q`` (see module doc)."""
    q = np.asarray(q, dtype=float)
    q_d = np.asarray(q_d, dtype=float)
    p_rp = 0.5 * (gains.attitude_p[0] + gains.attitude_p[1])
    yaw_w = min(max(gains.attitude_p[2] / p_rp, 0.0), 1.0) if p_rp > 0.0 else 0.0
    e_z = quat_rotate(q, (0.0, 0.0, 1.0))
    e_z_d = quat_rotate(q_d, (0.0, 0.0, 1.0))
    q_red = quat_between(e_z, e_z_d)
    if abs(q_red[1]) > 1.0 - 1e-5 or abs(q_red[2]) > 1.0 - 1e-5:
        # thrust axes opposite: the reduced attitude is not unique, so track the full one
        q_red = q_d
    else:
        q_red = quat_multiply(q_red, q)
    # what remains from q_red to q_d is a rotation about the desired thrust axis (the yaw)
    q_mix = quat_multiply(_conj(q_red), q_d)
    if q_mix[0] < 0.0:
        q_mix = -q_mix
    w = min(max(q_mix[0], -1.0), 1.0)
    z = min(max(q_mix[3], -1.0), 1.0)
    q_yaw = np.array([math.cos(yaw_w * math.acos(w)), 0.0, 0.0, math.sin(yaw_w * math.asin(z))])
    q_cmd = quat_multiply(q_red, q_yaw)
    q_e = quat_multiply(_conj(q), q_cmd)
    if q_e[0] < 0.0:
        q_e = -q_e
    e = 2.0 * q_e[1:]
    p = np.array([gains.attitude_p[0], gains.attitude_p[1], p_rp if yaw_w > 1e-4 else 0.0])
    rate_sp = p * e
    # the commanded yaw rate is about the vertical: in body axes, the NED z axis seen from the body
    if yaw_rate_ff:
        rate_sp += yaw_rate_ff * quat_rotate_inv(q, (0.0, 0.0, 1.0))
    lim = np.asarray(gains.max_rate, dtype=float)
    return np.minimum(lim, np.maximum(-lim, rate_sp))


class Px4RateControl:
    """Body-rate setpoint to body moment (N·m, FRD), PX4's rate loop per unit inertia."""

    def __init__(self, gains: Px4AttitudeGains, inertia: np.ndarray):
        self.g = gains
        self.inertia = np.asarray(inertia, dtype=float)
        self.integral = np.zeros(3)
        self._last_rates: np.ndarray | None = None

    def update(self, rate_sp, rates, dt: float) -> np.ndarray:
        w = np.asarray(rates, dtype=float)
        e = np.asarray(rate_sp, dtype=float) - w
        w_dot = np.zeros(3) if self._last_rates is None else (w - self._last_rates) / dt
        self._last_rates = w.copy()
        lim = self.g.integral_limit
        self.integral = np.minimum(lim, np.maximum(-lim, self.integral + e * dt))
        g = self.g
        alpha = (np.asarray(g.rate_p) * e + np.asarray(g.rate_i) * self.integral
                 - np.asarray(g.rate_d) * w_dot)  # fmt: skip
        return self.inertia @ alpha

    def reset(self) -> None:
        self.integral[:] = 0.0
        self._last_rates = None


class Px4AttitudeControl:
    """Attitude (or body-rate) setpoint to body moment: the two PX4 loops in cascade."""

    def __init__(self, gains: Px4AttitudeGains, inertia: np.ndarray):
        self.gains = gains
        self.rate = Px4RateControl(gains, inertia)
        self.last_rate_sp = np.zeros(3)

    def update(self, q, rates, dt: float, q_d=None, rate_sp=None) -> np.ndarray:
        """Moment (N·m, FRD) tracking ``q_d`` (with ``rate_sp[2]`` as the yaw-rate feed-forward
        if both are given), or the body rates ``rate_sp`` alone when ``q_d`` is None."""
        if q_d is not None:
            ff = 0.0 if rate_sp is None else float(rate_sp[2])
            sp = attitude_rate_setpoint(q, q_d, self.gains, ff)
        else:
            lim = np.asarray(self.gains.max_rate, dtype=float)
            raw = np.zeros(3) if rate_sp is None else np.asarray(rate_sp, dtype=float)
            sp = np.minimum(lim, np.maximum(-lim, raw))
        self.last_rate_sp = sp
        return self.rate.update(sp, rates, dt)

    def reset(self) -> None:
        self.rate.reset()
