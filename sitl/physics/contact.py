"""Bumper–wall contact of Chapter 2.2: geometry (2.15)–(2.23), forces (2.10)–(2.14), (2.24)–(2.25).

A wall is a plane given by its unit normal ``e_N`` (NED, pointing out of the wall into the free
space, as in the thesis) and an offset ``c`` so that the wall surface is ``e_N · x = c``; a point
``x`` penetrates the wall by ``δ = c − e_N · x`` when that is positive. The thesis's wall at
``X = d`` facing the vehicle is ``e_N = (−1, 0, 0)``, ``c = −d``; (2.21) is then
``δ = p_C · (−e_N) − d``. Walls are rows ``(e_Nx, e_Ny, e_Nz, c)`` of a ``(n_walls, 4)`` array,
optionally followed by the contact law of each bumper against that wall: for bumper j the
columns ``4 + 3j … 6 + 3j`` are factors on k, n and μ_C of (2.10)–(2.14) (``WALL_COLUMNS`` = 16
columns; a 4-column array is the thesis's law, the same for every contact). Plug-in effects
change these factors (``sitl.effects.Effect.contact_law``).

Closed-form contact point. The thesis intersects each bumper circle with the wall (2.16), takes
the two intersection points and bisects them (2.17)–(2.18), flipping the sign when more than
half the circle is inside the wall. The bisector of the chord is the direction, within the
circle plane, of the deepest point of the circle, so the same point follows without solving
(2.16): with û and ŵ = n̂_b × û the in-plane unit vectors, a = û·e_N and b = ŵ·e_N, the circle
point ``p_B + R (cos β û + sin β ŵ)`` has penetration ``c − e_N·p_B − R (a cos β + b sin β)``,
largest at ``(cos β, sin β) = −(a, b)/√(a²+b²)``, where ``δ = c − e_N·p_B + R √(a²+b²)``.
This needs no sign rule and stays defined when the circle is wholly inside the wall.
"""

from __future__ import annotations

import math

from numba import njit

from sitl.physics.quat import add, cross, dot, rotate_inv, row, scale, sub

# Below this |in-plane component of e_N| the circle is parallel to the wall and every point is
# equally deep; the circle centre is then taken as the contact point.
_PARALLEL_EPS = 1e-12


@njit(cache=True, error_model="numpy")
def bumper_geometry(m, j, pos, q, e_n, c):
    """Deepest point of bumper circle j against one wall.

    Args:
        m: ModelArrays.
        j: bumper index 0..3 (starboard front, starboard rear, port rear, port front).
        pos: CM position, NED (m).
        q: attitude quaternion, body FRD → NED.
        e_n: wall unit normal, NED, pointing into free space.
        c: wall offset (m), wall surface ``e_N · x = c``.

    Returns:
        (δ, r_C): penetration (m, positive inside the wall) by (2.21), and the contact point
        relative to the CM in FRD body components (m) by (2.19)–(2.20).
    """
    return bumper_geometry_body(m, j, c - dot(e_n, pos), rotate_inv(q, e_n))


@njit(cache=True, error_model="numpy")
def bumper_geometry_body(m, j, clearance_cm, e_n_body):
    """:func:`bumper_geometry` with the wall already seen from the body.

    ``clearance_cm = c − e_N·p`` (m; minus the CM's distance from the wall) and ``e_n_body`` is
    e_N in FRD components; both are shared by the four bumpers, so the derivative needs one
    rotation per wall. Every projection onto e_N is then a body-frame dot product, which is
    the same number as in NED since rotations keep dot products.
    """
    r_b = row(m.bumper_centre, j)
    u_b = row(m.bumper_u, j)
    w_b = row(m.bumper_w, j)
    a = dot(u_b, e_n_body)
    b = dot(w_b, e_n_body)
    s = math.sqrt(a * a + b * b)
    if s > _PARALLEL_EPS:
        # r_BC of (2.18), in body components: R times the unit in-plane direction into the wall.
        r_bc = scale(-m.bumper_radius / s, add(scale(a, u_b), scale(b, w_b)))
    else:
        r_bc = (0.0, 0.0, 0.0)
    # (2.21): δ = c − e_N·p_C with p_C = p + q ⊙ (r_B + r_BC); here e_N·(q ⊙ r_B) = e_Nb·r_B.
    delta = clearance_cm - dot(e_n_body, r_b) + m.bumper_radius * s
    r_c = add(r_b, r_bc)  # (2.20): p_C − p in body components
    return delta, r_c


WALL_COLUMNS = 16  # e_N (3), c, then (k, n, μ_C) factors for each of the 4 bumpers


@njit(cache=True, error_model="numpy")
def law_factors(walls, k, j):
    """(k, n, μ_C) factors of bumper j against wall k (1, 1, 1 for a 4-column wall array)."""
    if walls.shape[1] < WALL_COLUMNS:
        return 1.0, 1.0, 1.0
    return walls[k, 4 + 3 * j], walls[k, 5 + 3 * j], walls[k, 6 + 3 * j]


@njit(cache=True, error_model="numpy")
def contact_force(m, r_c, v, w, e_n_body, delta, v_i):
    """The thesis's contact law, the same for every contact (:func:`contact_force_law`)."""
    return contact_force_law(m, r_c, v, w, e_n_body, delta, v_i, 1.0, 1.0, 1.0)


@njit(cache=True, error_model="numpy")
def contact_force_law(m, r_c, v, w, e_n_body, delta, v_i, k_factor, n_factor, mu_factor):
    """Normal and friction force of one penetrating bumper, (2.10)–(2.14) and (2.22)–(2.24).

    Everything is in FRD body components: (2.22)'s contact-point velocity before its rotation
    into NED, and e_N rotated into the body. The dot products of (2.12) and (2.23) are the same
    in either frame, and (2.24)'s final rotation into the body is then not needed.

    Args:
        m: ModelArrays.
        r_c: contact point relative to the CM, FRD (m).
        v: CM velocity, FRD (m/s).
        w: angular velocity, FRD (rad/s).
        e_n_body: wall unit normal in FRD components.
        delta: penetration δ > 0 (m).
        v_i: latched impact speed v_i (m/s), already floored at ``m.v_i_min``.
        k_factor, n_factor, mu_factor: this contact's k, n and μ_C as factors on the model's.

    Returns:
        (F_n, δ̇, F_C): normal force magnitude (N, never negative), penetration rate (m/s) and
        the bumper's total contact force on the vehicle F_Cj in FRD components (N).
    """
    p_c_dot = add(v, cross(w, r_c))  # (2.22), body components
    delta_dot = -dot(p_c_dot, e_n_body)  # (2.23)
    k_c = m.k_contact * k_factor
    lam = m.hm_factor * k_c / v_i  # (2.11)
    dn = delta ** (m.n_contact * n_factor)
    # (2.10). When the bumper springs back faster than the wall can follow, the damping term
    # would make F_n negative, i.e. the wall would pull the bumper; a wall cannot pull, so the
    # force is held at zero instead.
    f_n = max(0.0, lam * dn * delta_dot + k_c * dn)
    # (2.12), written for any wall: the velocity less its normal part.
    v_t = sub(p_c_dot, scale(dot(p_c_dot, e_n_body), e_n_body))
    speed_t = math.sqrt(dot(v_t, v_t))
    # (2.13)–(2.14) together: μ(|v_t|) v_t/|v_t| = μ_C v_t / max(|v_t|, v_th), which is also
    # well defined at v_t = 0.
    f_f = scale(-m.mu_c * mu_factor * f_n / max(speed_t, m.v_th), v_t)
    f_c = add(scale(f_n, e_n_body), f_f)  # (2.24)
    return f_n, delta_dot, f_c


@njit(cache=True, error_model="numpy")
def impact_speed(m, delta_dot):
    """The v_i of (2.11) to latch at contact onset, floored so that λ stays finite.

    A grazing contact (δ̇ → 0 at onset) would give λ → ∞ in (2.11); the floor ``v_i_min`` is a
    parameter of ours, not of the thesis.
    """
    return max(delta_dot, m.v_i_min)
