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
# each call) but ~0.1 µs per array. The Python side therefore passes the model as one flat
# array (:func:`flatten`) and the kernel's entry points rebuild the named tuple inside compiled
# code (:func:`unflatten`).
_SCALARS = (
    "mass", "gravity", "k_t", "k_d", "j_r", "omega_min", "omega_max", "motor_tau",
    "bumper_radius", "k_contact", "n_contact", "hm_factor", "mu_c", "v_th", "v_i_min",
)  # fmt: skip


@njit(cache=True, error_model="numpy")
def unpack(scalars, inertia, inertia_inv, rotor_pos, rotor_spin, bumper_centre, bumper_u, bumper_w):
    """ModelArrays from its scalars (in the order of ``_SCALARS``) and arrays, in compiled code."""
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


# The same numbers as one flat array: one argument is the cheapest call of all (each array
# argument costs ~0.1 µs to type, a tuple of them ~1.3 µs, at every call from Python).
_ARRAYS = (("inertia", (3, 3)), ("inertia_inv", (3, 3)), ("rotor_pos", (4, 3)),
           ("rotor_spin", (4,)), ("bumper_centre", (4, 3)), ("bumper_u", (4, 3)),
           ("bumper_w", (4, 3)))  # fmt: skip
N_SCALARS = len(_SCALARS)
MODEL_SIZE = N_SCALARS + 9 + 9 + 12 + 4 + 12 + 12 + 12


def flatten(m: ModelArrays) -> np.ndarray:
    """The model as one float64 array of MODEL_SIZE (inverse: :func:`unflatten`)."""
    parts = [np.array([float(getattr(m, name)) for name in _SCALARS])]
    for name, shape in _ARRAYS:
        a = np.asarray(getattr(m, name), dtype=float)
        if a.shape != shape:
            raise ValueError(f"model {name} has shape {a.shape}, expected {shape}")
        parts.append(a.ravel())
    return np.ascontiguousarray(np.concatenate(parts))


@njit(cache=True, error_model="numpy")
def unflatten(flat):
    """:func:`flatten`'s array back to ModelArrays, inside compiled code (views, no copies)."""
    o = N_SCALARS
    inertia = flat[o : o + 9].reshape((3, 3))
    inertia_inv = flat[o + 9 : o + 18].reshape((3, 3))
    rotor_pos = flat[o + 18 : o + 30].reshape((4, 3))
    rotor_spin = flat[o + 30 : o + 34]
    bumper_centre = flat[o + 34 : o + 46].reshape((4, 3))
    bumper_u = flat[o + 46 : o + 58].reshape((4, 3))
    bumper_w = flat[o + 58 : o + 70].reshape((4, 3))
    return unpack(flat[:o], inertia, inertia_inv, rotor_pos, rotor_spin, bumper_centre,
                  bumper_u, bumper_w)  # fmt: skip


# Layout of the one in/out array of the kernel's entry points (sitl.physics.integrator
# .advance_io; sizes for n_walls = nw), which sitl.simulator.Simulator keeps its state in.
IO_T0, IO_T1, IO_H, IO_RTOL, IO_H_MAX, IO_ONSET_TOL, IO_TOUCHED = range(7)
IO_Y = 8
IO_CMD = IO_Y + N_STATE
IO_GAIN = IO_CMD + 4
IO_WRENCH = IO_GAIN + 4
IO_ATOL = IO_WRENCH + 6
IO_LATCH = IO_ATOL + N_STATE  # then latch (4·nw), peaks (8·nw), peak_total (1), events (8·nw)


def io_size(nw: int) -> int:
    """Length of :func:`advance_io`'s array for ``nw`` walls."""
    return IO_LATCH + 4 * nw + 8 * nw + 1 + 8 * nw
