"""The numbers the compiled kernel needs, packed once per vehicle.

``ModelArrays`` is a plain named tuple of floats and float64 arrays so that numba can take it
as one argument. It is built from a validated :class:`sitl.vehicle.Vehicle` by
:func:`sitl.vehicle.Vehicle.model_arrays`; nothing in the kernel reads a parameter file.

State vector layout (length ``N_STATE``), all SI:

====== ======= ==========================================================
index  symbol  meaning
====== ======= ==========================================================
0:3    p       CM position, NED inertial frame (m)
3:6    v       CM velocity, FRD body components (m/s), as in (2.1)
6:10   q       attitude quaternion (w, x, y, z), body FRD → NED
10:13  ω       angular velocity, FRD body components (rad/s)
13:17  Ω       actual rotor speeds (rad/s, non-negative magnitudes)
====== ======= ==========================================================
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

N_STATE = 17
P, V, Q, W, ROTOR = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 17)


class ModelArrays(NamedTuple):
    """Vehicle, contact and environment constants in SI units (see module docstring)."""

    mass: float  # kg
    inertia: np.ndarray  # (3, 3) kg·m² about the CM, FRD
    inertia_inv: np.ndarray  # (3, 3)
    gravity: float  # m/s², along +z of NED
    rotor_pos: np.ndarray  # (4, 3) r_Tj, m, FRD
    rotor_spin: np.ndarray  # (4,) sign of rotor j's spin about body +z: (-1)^j of (2.7)-(2.8)
    k_t: float  # N/(rad/s)²
    k_d: float  # N·m/(rad/s)²
    j_r: float  # kg·m², one propeller about its axis
    omega_min: float  # rad/s
    omega_max: float  # rad/s
    motor_tau: float  # s; 0 means ideal motors (Ω = Ω_cmd)
    bumper_centre: np.ndarray  # (4, 3) r_Bj, m, FRD
    bumper_u: np.ndarray  # (4, 3) unit vector in the circle plane, FRD
    bumper_w: np.ndarray  # (4, 3) n̂_b × û_b, the second in-plane unit vector, FRD
    bumper_radius: float  # R_b, m
    k_contact: float  # k of (2.10), N/m^n
    n_contact: float  # n of (2.10)
    hm_factor: float  # 6(1-e)/((2e-1)²+3) of (2.11), dimensionless
    mu_c: float  # Coulomb coefficient of (2.14)
    v_th: float  # m/s, threshold speed of (2.14)
    v_i_min: float  # m/s, floor on the latched impact speed v_i of (2.11)


# Calling a compiled function costs ~60 µs per named-tuple argument (numba types every field on
# each call) but well under 1 µs per array. The Python side therefore passes the model as a
# few arrays and the kernel's entry points rebuild the named tuple inside compiled code.
_SCALARS = (
    "mass", "gravity", "k_t", "k_d", "j_r", "omega_min", "omega_max", "motor_tau",
    "bumper_radius", "k_contact", "n_contact", "hm_factor", "mu_c", "v_th", "v_i_min",
)  # fmt: skip


def pack(m: ModelArrays) -> tuple[np.ndarray, ...]:
    """(scalars, inertia, inertia_inv, rotor_pos, rotor_spin, bumper_centre, bumper_u, bumper_w)."""
    scalars = np.array([float(getattr(m, name)) for name in _SCALARS])
    return (
        scalars, m.inertia, m.inertia_inv, m.rotor_pos, m.rotor_spin,
        m.bumper_centre, m.bumper_u, m.bumper_w,
    )  # fmt: skip


@njit(cache=True)
def unpack(scalars, inertia, inertia_inv, rotor_pos, rotor_spin, bumper_centre, bumper_u, bumper_w):
    """Inverse of :func:`pack`, inside compiled code (the order must match ``_SCALARS``)."""
    return ModelArrays(
        mass=scalars[0],
        inertia=inertia,
        inertia_inv=inertia_inv,
        gravity=scalars[1],
        rotor_pos=rotor_pos,
        rotor_spin=rotor_spin,
        k_t=scalars[2],
        k_d=scalars[3],
        j_r=scalars[4],
        omega_min=scalars[5],
        omega_max=scalars[6],
        motor_tau=scalars[7],
        bumper_centre=bumper_centre,
        bumper_u=bumper_u,
        bumper_w=bumper_w,
        bumper_radius=scalars[8],
        k_contact=scalars[9],
        n_contact=scalars[10],
        hm_factor=scalars[11],
        mu_c=scalars[12],
        v_th=scalars[13],
        v_i_min=scalars[14],
    )
