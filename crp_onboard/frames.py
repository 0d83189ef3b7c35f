"""Attitude and frame helpers of the flight code (numpy only; the simulator has its own).

Frames as everywhere in crp: NED inertial, FRD body, SI units. Quaternions are Hamilton
``(w, x, y, z)`` rotating FRD body components into NED components, as MAVLink's
ATTITUDE_QUATERNION. The thesis's inertial Z axis points up; in NED "up" is ``UP = (0, 0, −1)``.
"""

from __future__ import annotations

import math

import numpy as np

G = 9.80665  # m/s², standard gravity: the unit of the thesis's "1 g" threshold (5.2)
UP = np.array([0.0, 0.0, -1.0])  # NED: the thesis's e_Z
GRAVITY_NED = np.array([0.0, 0.0, G])  # g, NED m/s²


def cross(a, b) -> np.ndarray:
    """a × b of 3-vectors (np.cross is slow on tiny arrays; so is numpy-scalar arithmetic)."""
    a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else a
    b0, b1, b2 = b.tolist() if isinstance(b, np.ndarray) else b
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def rotate(q, v) -> np.ndarray:
    """q ⊙ v: FRD body components of ``v`` to NED components.

    v' = v + w t + (x, y, z) × t with t = 2 (x, y, z) × v, in plain floats: on 3-vectors the
    numpy calls cost more than the arithmetic (this runs several times per 200 Hz sample)."""
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else q
    a, b, c = v.tolist() if isinstance(v, np.ndarray) else v
    tx, ty, tz = 2.0 * (y * c - z * b), 2.0 * (z * a - x * c), 2.0 * (x * b - y * a)
    return np.array((a + w * tx + y * tz - z * ty, b + w * ty + z * tx - x * tz,
                     c + w * tz + x * ty - y * tx))  # fmt: skip


def rotation_matrix(q) -> tuple:
    """R(q̂) as nested float tuples (FRD → NED), for the per-sample arithmetic in plain floats
    (:attr:`crp_onboard.messages.Sample.rotation` keeps it, computed once per sample)."""
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else (float(c) for c in q)
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def apply(r, v) -> tuple[float, float, float]:
    """R v for a :func:`rotation_matrix` ``r`` and a 3-vector ``v``, as three floats."""
    a, b, c = v.tolist() if isinstance(v, np.ndarray) else v
    r0, r1, r2 = r
    return (r0[0] * a + r0[1] * b + r0[2] * c, r1[0] * a + r1[1] * b + r1[2] * c,
            r2[0] * a + r2[1] * b + r2[2] * c)  # fmt: skip


def rotate_inv(q, v) -> np.ndarray:
    """q⁻¹ ⊙ v: NED components of ``v`` to FRD body components."""
    return rotate((q[0], -q[1], -q[2], -q[3]), v)


def multiply(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b (apply b, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def attitude_error(q, q_d) -> np.ndarray:
    """Rotation vector (rad, FRD) that takes attitude ``q`` to ``q_d``, the short way round."""
    e = multiply((q[0], -q[1], -q[2], -q[3]), q_d)  # q⁻¹ ⊗ q_d, in body axes
    if e[0] < 0.0:
        e = -e
    s = math.sqrt(e[1] * e[1] + e[2] * e[2] + e[3] * e[3])
    if s < 1e-12:
        return np.zeros(3)
    return (2.0 * math.atan2(s, e[0]) / s) * e[1:]


def from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion from PX4's Z-Y-X Euler angles (rad)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def yaw_of(q) -> float:
    """Heading ψ (rad) of a quaternion, Z-Y-X."""
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def from_rotation_matrix(r: np.ndarray) -> np.ndarray:
    """Quaternion (w ≥ 0) of a body→NED rotation matrix (Shepperd's branch choice)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q) / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q if q[0] >= 0.0 else -q


def attitude_with_thrust_along(direction, yaw: float) -> np.ndarray:
    """The attitude whose thrust axis (body −z) points along ``direction`` (NED) and whose
    heading is as close to ``yaw`` (rad) as that allows: b3 = −direction, b1 in the plane of
    b3 and the heading, as a position controller builds its attitude setpoint."""
    d = np.asarray(direction, dtype=float)
    b3 = -d / math.hypot(*d)
    heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b2 = cross(b3, heading)
    n = math.hypot(*b2)
    b2 = b2 / n if n > 1e-9 else np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    b1 = cross(b2, b3)
    return from_rotation_matrix(np.array((b1, b2, b3)).T)
