"""Inclination ζ of (3.1)–(3.2) and the response categories of §3.4.

Categories, from the inclination after the first contact: AB (ζ ≤ −60°), AS (−60° < ζ ≤ −30°),
L (−30° < ζ ≤ 30°), TS (30° < ζ ≤ 60°), TB (ζ > 60°). The thesis classifies by eye and by the
inclination "after the first contact"; we make that precise: within ``window`` seconds after the
first contact, the first excursion out of (−30°, 30°] sets the direction (toward or away), and
the extreme inclination reached in that direction sets Small or Big. A vehicle that never
leaves the band is L.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.rotations import cross3, quat_rotate, quat_rotate_many

CATEGORIES = ("AB", "AS", "L", "TS", "TB")
UP = np.array([0.0, 0.0, -1.0])  # NED


def wall_tangent(e_n) -> np.ndarray:
    """e_T of (2.9) for a vertical wall: horizontal, in the wall plane (NED)."""
    t = cross3(UP, np.asarray(e_n, dtype=float))
    n = np.linalg.norm(t)
    if n < 1e-12:
        raise ValueError("inclination is defined for vertical walls only")
    return t / n


def inclination(q, e_n) -> float:
    """ζ (rad) by (3.1): the angle between the body −z axis, projected onto the vertical plane
    normal to the wall, and the vertical; positive when the thrust is directed into the wall."""
    e_z_i = quat_rotate(q, (0.0, 0.0, -1.0))  # (3.2)
    e_t = wall_tangent(e_n)
    w = e_z_i - (e_z_i @ e_t) * e_t
    n = np.linalg.norm(w)
    if n < 1e-12:  # body z along the wall tangent: the projection vanishes
        return math.copysign(math.pi / 2, 1.0)
    angle = math.acos(max(-1.0, min(1.0, float(w @ UP) / n)))
    into_wall = float(w @ -np.asarray(e_n, dtype=float))
    return angle if into_wall >= 0.0 else -angle


def inclination_many(q: np.ndarray, e_n) -> np.ndarray:
    """:func:`inclination` for each row of an (N, 4) quaternion array."""
    e_n = np.asarray(e_n, dtype=float)
    up_body = quat_rotate_many(q, np.tile([0.0, 0.0, -1.0], (len(q), 1)))  # (3.2)
    e_t = wall_tangent(e_n)
    w = up_body - np.outer(up_body @ e_t, e_t)
    n = np.linalg.norm(w, axis=1)
    cos = np.divide(w @ UP, n, out=np.zeros_like(n), where=n > 1e-12)
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    return np.where(w @ -e_n >= 0.0, angle, -angle)


def classify(zeta: np.ndarray) -> str:
    """Category from the inclination series (rad) after the first contact (see module doc)."""
    lo, hi = math.radians(-30.0), math.radians(30.0)
    out = np.flatnonzero((zeta <= lo) | (zeta > hi))
    if out.size == 0:
        return "L"
    if zeta[out[0]] > hi:
        return "TB" if zeta.max() > math.radians(60.0) else "TS"
    return "AB" if zeta.min() <= math.radians(-60.0) else "AS"


def first_peak(t: np.ndarray, x: np.ndarray, hold: float = 0.05, floor: float = 0.0):
    """The first local maximum of ``x`` that is not exceeded for ``hold`` seconds after it.

    Returns (index, value), or (None, nan) if x never exceeds ``floor``.
    """
    n = len(x)
    i = 0
    while i < n:
        if x[i] > floor:
            j_end = np.searchsorted(t, t[i] + hold, side="right")
            window = x[i:j_end]
            k = int(np.argmax(window))
            if k == 0:
                return i, float(x[i])
            i += max(k, 1)
        else:
            i += 1
    return None, math.nan
