"""Attitude helpers (numpy, outside the compiled kernel).

Quaternions are Hamilton ``(w, x, y, z)`` rotating FRD body components into NED components, as
in MAVLink. Euler angles are PX4's Tait–Bryan Z-Y-X (yaw ψ, pitch θ, roll φ), radians.
"""

from __future__ import annotations

import math

import numpy as np


def cross3(a, b) -> np.ndarray:
    """a × b for 3-vectors (numpy's cross costs ~40 µs a call on small arrays)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def quat_rotate(q, v) -> np.ndarray:
    """q ⊙ v: body components to NED components."""
    w, x, y, z = q
    v0, v1, v2 = v
    # t = 2 u × v, v' = v + w t + u × t (u the vector part)
    t0, t1, t2 = 2.0 * (y * v2 - z * v1), 2.0 * (z * v0 - x * v2), 2.0 * (x * v1 - y * v0)
    return np.array(
        [
            v0 + w * t0 + (y * t2 - z * t1),
            v1 + w * t1 + (z * t0 - x * t2),
            v2 + w * t2 + (x * t1 - y * t0),
        ]
    )


def quat_rotate_inv(q, v) -> np.ndarray:
    """q⁻¹ ⊙ v: NED components to body components."""
    w, x, y, z = q
    return quat_rotate((w, -x, -y, -z), v)


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b."""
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


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Z-Y-X Euler angles (rad) to the body→NED quaternion."""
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


def euler_from_quat(q) -> tuple[float, float, float]:
    """Body→NED quaternion to Z-Y-X Euler angles (roll, pitch, yaw), rad."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def yaw_from_quat(q) -> float:
    """Heading (rad) of a body→NED quaternion (the Z-Y-X yaw of :func:`euler_from_quat`)."""
    return math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))


def rotation_matrix(q) -> np.ndarray:
    """The 3×3 matrix R with v_NED = R v_FRD."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_rotate_many(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise q ⊙ v for (N, 4) quaternions and (N, 3) vectors."""
    u = q[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + q[:, :1] * t + np.cross(u, t)


def euler_from_quat_many(q: np.ndarray) -> np.ndarray:
    """Row-wise Z-Y-X Euler angles (N, 3) = (roll, pitch, yaw), rad, of (N, 4) quaternions."""
    w, x, y, z = q.T
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])
