"""The pinned-case manoeuvre (ours, past the thesis): arrest, let go, re-catch.

A steep collision (ζ above about 28°) turns the thrust axis into the wall within ~0.1 s. While a
bumper is pressed on the wall, the moments about the contacting bumper P (distance R from the
CM, R ≈ 0.28 m on Navi) are, with collective T pointing into the wall and the rotors' largest
moment T·x for that collective (two rotors on, two off; x ≈ 0.126 m on Navi), in the sense that
rights the vehicle::

    M_P = T·x − T·R + m g R cos(tilt)

so every newton of thrust while pinned costs T(R − x) > 0 of righting moment: the attitude loop
cannot turn the vehicle off the wall however it is tuned, and only gravity's moment about P
rights it. The manoeuvre therefore:

1. **arrests** the rotation into the wall first (the usual upright setpoint, full moment), while
   the thrust axis still turns toward −ê_N faster than ``arrest_rate``;
2. **lets go**: zero collective and the measured body rates as the rate setpoint (no moment is
   asked, so with zero thrust the rotors idle): the wall's normal force vanishes with the thrust,
   and gravity's moment about the contacting bumper swings the CM out and the vehicle upright;
3. **re-catches** as soon as the thrust axis is more than ``pinned_angle`` from −ê_N: the
   normal recovery law takes over with the vehicle off the wall.

It needs only the attitude estimate, the gyro and ê_N, all within the thesis's sensing.
"""

from __future__ import annotations

import math

import numpy as np

from crp_onboard.frames import apply, rotation_matrix

ARREST, RELEASE = "arrest", "release"


def into_wall(q, e_n, rotation=None) -> float:
    """cos of the angle between the thrust axis and −ê_N (1: thrust straight into the wall);
    ``rotation``: R(q̂) if already known (``Sample.rotation``)."""
    r0, r1, r2 = rotation_matrix(q) if rotation is None else rotation
    e0, e1, e2 = e_n
    return float(r0[2] * e0 + r1[2] * e1 + r2[2] * e2)  # (−b) · ê_N, b = −R e_z


def into_wall_rate(q, gyro, e_n, rotation=None) -> float:
    """d/dt of :func:`into_wall` (1/s) from the body rates (FRD, rad/s): > 0 while the thrust
    axis turns toward the wall. ḃ = ω_NED × b for the thrust axis b."""
    rot = rotation_matrix(q) if rotation is None else rotation
    b0, b1, b2 = -rot[0][2], -rot[1][2], -rot[2][2]
    w0, w1, w2 = apply(rot, gyro)
    e0, e1, e2 = e_n
    return -float((w1 * b2 - w2 * b1) * e0 + (w2 * b0 - w0 * b2) * e1 + (w0 * b1 - w1 * b0) * e2)


def state(q, gyro, e_n, pinned_angle: float, arrest_rate: float, rotation=None) -> str | None:
    """``None`` (not pinned: the normal law), ``"arrest"`` or ``"release"`` (see module doc);
    ``rotation``: R(q̂) if already known."""
    e = e_n.tolist() if isinstance(e_n, np.ndarray) else e_n
    if not all(map(math.isfinite, e)):
        return None
    rot = rotation_matrix(q) if rotation is None else rotation
    if into_wall(q, e, rot) <= math.cos(pinned_angle):
        return None
    return ARREST if into_wall_rate(q, gyro, e, rot) > arrest_rate else RELEASE
