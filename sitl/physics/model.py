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
