"""Quaternion and 3-vector helpers for the compiled physics kernel.

Vectors and quaternions are plain tuples of floats so that numba keeps them in registers
(no heap allocation inside the right-hand side, which runs millions of times per study).

Convention (used everywhere in ``sitl``): Hamilton quaternions ``q = (w, x, y, z)`` that
rotate FRD body components into NED inertial components, ``v_I = q ⊙ v_B``, the same as
MAVLink's ATTITUDE_QUATERNION and PX4's ``vehicle_attitude``.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def cross(a, b):
    """a × b."""
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


@njit(cache=True, error_model="numpy")
def dot(a, b):
    """a · b."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, error_model="numpy")
def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True, error_model="numpy")
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, error_model="numpy")
def scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


@njit(cache=True, error_model="numpy")
def norm(a):
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@njit(cache=True, error_model="numpy")
def rotate(q, v):
    """q ⊙ v: body (FRD) components to inertial (NED) components.

    Uses v' = v + 2 w (u × v) + 2 u × (u × v) with u the vector part, which is the
    expansion of q ⊗ (0, v) ⊗ q* for a unit quaternion.
    """
    w = q[0]
    u = (q[1], q[2], q[3])
    t = scale(2.0, cross(u, v))
    return add(add(v, scale(w, t)), cross(u, t))


@njit(cache=True, error_model="numpy")
def rotate_inv(q, v):
    """q⁻¹ ⊙ v: inertial (NED) components to body (FRD) components."""
    return rotate((q[0], -q[1], -q[2], -q[3]), v)


@njit(cache=True, error_model="numpy")
def mat_vec(m, v):
    """3×3 array times a 3-tuple."""
    return (
        m[0, 0] * v[0] + m[0, 1] * v[1] + m[0, 2] * v[2],
        m[1, 0] * v[0] + m[1, 1] * v[1] + m[1, 2] * v[2],
        m[2, 0] * v[0] + m[2, 1] * v[1] + m[2, 2] * v[2],
    )


@njit(cache=True, error_model="numpy")
def row(a, i):
    """Row i of an (N, 3) array as a 3-tuple."""
    return (a[i, 0], a[i, 1], a[i, 2])
