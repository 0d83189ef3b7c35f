"""Adaptive, linearly implicit integration of the model across contact onset and release.

Why implicit. The regularized friction of (2.14) acts, while a bumper sticks to the wall, as a
viscous damper of ``μ_C F_n / v_th``: with the thesis's ``v_th = 1e-4 m/s`` and ~50 N of
normal force that is ~10⁵ N·s/m on an effective mass of ~0.15 kg, a time constant of a few
microseconds. An explicit method such as ode45 is held to microsecond steps for as long as the
bumper sticks. The second-order Rosenbrock method of Shampine & Reichelt (MATLAB's ode23s,
SIAM J. Sci. Comput. 18(1), 1997) is L-stable, so its step is set by accuracy alone; its
embedded third-order estimate gives error control like ode45's.

Away from the walls there is no contact force and nothing stiff, so a step there uses the
explicit Bogacki–Shampine 3(2) pair (MATLAB's ode23, 4 derivative evaluations) instead of the
Rosenbrock step (20 evaluations with its Jacobian). A step is "away" when no bumper is in contact
and every bumper is more than ``FAR_CLEARANCE`` from every wall at its start; the contact-onset
check below applies to both kinds of step, so a bumper cannot enter a wall unnoticed.

Contact events. v_i of (2.11) is the penetration rate at the start of each contact of each
bumper. A step that ends with a new contact deeper than ``onset_tol`` is rejected and retried
with a step estimated by the secant on δ, so each contact starts within ``onset_tol`` (a few
micrometres) of δ = 0, where v_i is latched. A bumper whose δ falls back to ≤ 0 is released
at the end of that step, and its next contact latches a new v_i.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sitl.physics.contact import bumper_geometry_body, impact_speed
from sitl.physics.dynamics import contact_outputs, derivatives
from sitl.physics.model import (
    IO_ATOL,
    IO_CMD,
    IO_GAIN,
    IO_H,
    IO_H_MAX,
    IO_LATCH,
    IO_ONSET_TOL,
    IO_RTOL,
    IO_T0,
    IO_T1,
    IO_TOUCHED,
    IO_WRENCH,
    IO_Y,
    N_STATE,
    unflatten,
)
from sitl.physics.quat import add, cross, dot, rotate_inv

# ode23s constants
_D = 1.0 / (2.0 + math.sqrt(2.0))
_E32 = 6.0 + math.sqrt(2.0)

# Bogacki–Shampine 3(2) constants
_BS_A21, _BS_A32 = 0.5, 0.75
_BS_B = (2.0 / 9.0, 1.0 / 3.0, 4.0 / 9.0)
_BS_E = (-5.0 / 72.0, 1.0 / 12.0, 1.0 / 9.0, -1.0 / 8.0)  # 3rd minus 2nd order

# m; a bumper this far from every wall cannot reach it within one step of at most 5 ms unless
# it moves faster than 10 m/s.
FAR_CLEARANCE = 0.05

# Indices into the ``stats`` counters.
STAT_STEPS, STAT_REJECTED, STAT_RHS = 0, 1, 2


@njit(cache=True, error_model="numpy")
def _lu_factor(a, piv):
    """In-place LU factorization with partial pivoting (Doolittle), for the small W matrix."""
    n = a.shape[0]
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        piv[k] = p
        if p != k:
            for c in range(n):
                tmp = a[k, c]
                a[k, c] = a[p, c]
                a[p, c] = tmp
        pivot = a[k, k]
        for i in range(k + 1, n):
            a[i, k] /= pivot
            f = a[i, k]
            if f != 0.0:
                for c in range(k + 1, n):
                    a[i, c] -= f * a[k, c]


@njit(cache=True, error_model="numpy")
def _lu_solve(lu, piv, b):
    """Solve (LU) x = b in place of b."""
    n = lu.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for i in range(n):
        s = b[i]
        for c in range(i):
            s -= lu[i, c] * b[c]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for c in range(i + 1, n):
            s -= lu[i, c] * b[c]
        b[i] = s / lu[i, i]


@njit(cache=True, error_model="numpy")
def _penetrations(y, m, walls, out):
    """δ of every bumper against every wall into ``out`` (4, n_walls)."""
    pos = (y[0], y[1], y[2])
    q = (y[6], y[7], y[8], y[9])
    for k in range(walls.shape[0]):
        e_n = (walls[k, 0], walls[k, 1], walls[k, 2])
        e_nb = rotate_inv(q, e_n)
        clearance_cm = walls[k, 3] - dot(e_n, pos)
        for j in range(4):
            out[j, k] = bumper_geometry_body(m, j, clearance_cm, e_nb)[0]


@njit(cache=True, error_model="numpy")
def _penetration_rate(y, m, walls, j, k):
    """δ̇ of bumper j against wall k (2.23), for latching v_i."""
    pos = (y[0], y[1], y[2])
    v = (y[3], y[4], y[5])
    q = (y[6], y[7], y[8], y[9])
    w = (y[10], y[11], y[12])
    e_n = (walls[k, 0], walls[k, 1], walls[k, 2])
    e_nb = rotate_inv(q, e_n)
    _, r_c = bumper_geometry_body(m, j, walls[k, 3] - dot(e_n, pos), e_nb)
    return -dot(add(v, cross(w, r_c)), e_nb)


@njit(cache=True, error_model="numpy")
def advance(
    y,
    t0,
    t1,
    h,
    cmd,
    thrust_gain,
    wrench,
    m,
    walls,
    latch,
    rtol,
    atol,
    h_max,
    onset_tol,
    peaks,
    peak_total,
    events,
    stats,
    vec,
    mat,
    piv,
    dwork,
    contacts,
):
    """Integrate ``y`` in place from t0 to t1 with the inputs held constant.

    Args:
        y: state (17,), updated in place.
        t0, t1: interval (s).
        h: first trial step (s); the step to try next is returned.
        cmd, thrust_gain, wrench: inputs, see :func:`sitl.physics.dynamics.derivatives`.
        m: ModelArrays.
        walls: (n_walls, 4).
        latch: (4, n_walls) latched v_i (m/s), 0 where not in contact; updated in place.
        rtol: relative tolerance.
        atol: (17,) absolute tolerance per state component.
        h_max: largest step (s).
        onset_tol: penetration (m) within which a new contact must begin.
        peaks: (4, n_walls, 2) running maxima of δ (m) and F_n (N) at accepted steps; updated.
        peak_total: (1,) running maximum of the summed F_n of all bumpers (N); updated.
        events: (4, n_walls, 2) time of the first onset and of the last release in [t0, t1]
            (s), NaN where none; overwritten.
        stats: (3,) int64 counters of accepted steps, rejected steps, RHS evaluations; added to.
        vec, mat, piv, dwork, contacts: work arrays (see :func:`work_size`), so
            that a step allocates nothing.

    Returns:
        The step size to try first on the next call (s).
    """
    n = N_STATE
    nw = walls.shape[0]
    f0, f1, f2, k1, k2, k3, y_new, y_tmp = (vec[0], vec[1], vec[2], vec[3], vec[4], vec[5],
                                            vec[6], vec[7])  # fmt: skip
    jac_raw, jac = mat[0], mat[1]
    d_start, d_end = dwork[0], dwork[1]
    for j in range(4):
        for k in range(nw):
            events[j, k, 0] = np.nan
            events[j, k, 1] = np.nan

    # A bumper that already penetrates at t0 (a state set by hand) is latched at once.
    _penetrations(y, m, walls, d_start)
    for j in range(4):
        for k in range(nw):
            if d_start[j, k] > 0.0 and latch[j, k] <= 0.0:
                latch[j, k] = impact_speed(m, _penetration_rate(y, m, walls, j, k))
                events[j, k, 0] = t0

    t = t0
    h = min(max(h, 1e-9), h_max)
    need_jacobian = True
    while t < t1:
        # The step actually taken; ``h`` keeps the size the error control asks for, so that a
        # step shortened to land on t1 does not shrink the next interval's steps.
        clipped = t + 1.01 * h >= t1
        hs = t1 - t if clipped else h

        if not clipped and h < 1e-12:
            raise RuntimeError("integrator step size underflow (state not finite?)")

        _penetrations(y, m, walls, d_start)
        # Explicit step when every bumper is clear of every wall (see module docstring).
        far = True
        for j in range(4):
            for k in range(nw):
                if latch[j, k] > 0.0 or d_start[j, k] > -FAR_CLEARANCE:
                    far = False

        if far:  # --- one Bogacki–Shampine step; k1..k3 hold the stages, f2 the last ---
            if need_jacobian:  # here: just f(y), kept across rejections
                derivatives(y, cmd, thrust_gain, wrench, m, walls, latch, f0)
                stats[STAT_RHS] += 1
                need_jacobian = False
            for i in range(n):
                y_tmp[i] = y[i] + hs * _BS_A21 * f0[i]
            derivatives(y_tmp, cmd, thrust_gain, wrench, m, walls, latch, k2)
            for i in range(n):
                y_tmp[i] = y[i] + hs * _BS_A32 * k2[i]
            derivatives(y_tmp, cmd, thrust_gain, wrench, m, walls, latch, k3)
            for i in range(n):
                y_new[i] = y[i] + hs * (_BS_B[0] * f0[i] + _BS_B[1] * k2[i] + _BS_B[2] * k3[i])
            derivatives(y_new, cmd, thrust_gain, wrench, m, walls, latch, f2)
            stats[STAT_RHS] += 3
            for i in range(n):
                # k1 holds the error estimate so that the test below serves both methods
                k1[i] = 6.0 * (
                    _BS_E[0] * f0[i] + _BS_E[1] * k2[i] + _BS_E[2] * k3[i] + _BS_E[3] * f2[i]
                )
                k2[i] = 0.0
                k3[i] = 0.0
        else:
            # --- one ode23s step ---
            if need_jacobian:  # f(y) and a forward-difference Jacobian, kept across rejections
                derivatives(y, cmd, thrust_gain, wrench, m, walls, latch, f0)
                for i in range(n):
                    dy_i = 1.4901161193847656e-08 * max(abs(y[i]), 1.0)
                    for c in range(n):
                        y_tmp[c] = y[c]
                    y_tmp[i] += dy_i
                    derivatives(y_tmp, cmd, thrust_gain, wrench, m, walls, latch, f1)
                    for r in range(n):
                        jac_raw[r, i] = (f1[r] - f0[r]) / dy_i
                stats[STAT_RHS] += n + 1
                need_jacobian = False
            for r in range(n):
                for c in range(n):
                    jac[r, c] = -hs * _D * jac_raw[r, c]
                jac[r, r] += 1.0
            _lu_factor(jac, piv)  # W = I − h d J

            for i in range(n):
                k1[i] = f0[i]
            _lu_solve(jac, piv, k1)
            for i in range(n):
                y_tmp[i] = y[i] + 0.5 * hs * k1[i]
            derivatives(y_tmp, cmd, thrust_gain, wrench, m, walls, latch, f1)
            for i in range(n):
                k2[i] = f1[i] - k1[i]
            _lu_solve(jac, piv, k2)
            for i in range(n):
                k2[i] += k1[i]
                y_new[i] = y[i] + hs * k2[i]
            derivatives(y_new, cmd, thrust_gain, wrench, m, walls, latch, f2)
            for i in range(n):
                k3[i] = f2[i] - _E32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - f0[i])
            _lu_solve(jac, piv, k3)
            stats[STAT_RHS] += 2

        err = 0.0
        finite = True
        for i in range(n):
            sc = atol[i] + rtol * max(abs(y[i]), abs(y_new[i]))
            e = abs(hs / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i]) / sc)
            if e > err:
                err = e
            elif e != e:  # NaN: the step blew up
                finite = False
        if not finite or err > 1.0:
            stats[STAT_REJECTED] += 1
            h = hs * (0.2 if not finite else max(0.2, 0.8 * err ** (-1.0 / 3.0)))
            continue

        # --- contact onset: cut the step so that a new contact starts near δ = 0 ---
        _penetrations(y_new, m, walls, d_end)
        h_onset = hs
        for j in range(4):
            for k in range(nw):
                if latch[j, k] <= 0.0 and d_end[j, k] > onset_tol:
                    d0 = min(d_start[j, k], 0.0)
                    frac = (0.5 * onset_tol - d0) / (d_end[j, k] - d0)
                    h_onset = min(h_onset, hs * min(max(frac, 0.01), 0.9))
        if h_onset < hs:
            stats[STAT_REJECTED] += 1
            h = h_onset
            continue

        # --- accept ---
        t = t1 if clipped else t + hs
        need_jacobian = True
        qn = math.sqrt(y_new[6] ** 2 + y_new[7] ** 2 + y_new[8] ** 2 + y_new[9] ** 2)
        for i in range(n):
            y[i] = y_new[i]
        for i in range(6, 10):
            y[i] /= qn
        for j in range(4):
            for k in range(nw):
                if latch[j, k] <= 0.0 and d_end[j, k] > 0.0:
                    latch[j, k] = impact_speed(m, _penetration_rate(y, m, walls, j, k))
                    if events[j, k, 0] != events[j, k, 0]:
                        events[j, k, 0] = t
                elif latch[j, k] > 0.0 and d_end[j, k] <= 0.0:
                    latch[j, k] = 0.0
                    events[j, k, 1] = t
        contact_outputs(y, m, walls, latch, contacts)
        total = 0.0
        for j in range(4):
            for k in range(nw):
                peaks[j, k, 0] = max(peaks[j, k, 0], contacts[j, k, 0])
                peaks[j, k, 1] = max(peaks[j, k, 1], contacts[j, k, 2])
                total += contacts[j, k, 2]
        peak_total[0] = max(peak_total[0], total)
        stats[STAT_STEPS] += 1

        fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.8 * err ** (-1.0 / 3.0)))
        h = min(hs * fac, h_max) if not clipped else max(h, min(hs * fac, h_max))
    return h


def work_size(nw: int) -> int:
    """Length of :func:`advance_io`'s float work array for ``nw`` walls."""
    n = N_STATE
    return 8 * n + 2 * n * n + 8 * nw + 24 * nw


@njit(cache=True, error_model="numpy")
def advance_io(io, model, walls, stats, work, piv):
    """:func:`advance` on one in/out array ``io`` (layout IO_*: t0, t1, the first trial step,
    rtol, h_max, onset_tol, then y, cmd, thrust_gain, wrench, atol, latch, peaks, peak_total,
    events), the model as ``sitl.physics.model.flatten``'s array and one float work array of
    :func:`work_size`: six arguments, the cheapest call from Python. The peaks are reset first;
    the step to try next goes to ``io[IO_H]``, and ``io[IO_TOUCHED]`` is 1 when a bumper
    touches a wall at the end or a contact began or ended within the interval, else 0.
    """
    n = N_STATE
    nw = walls.shape[0]
    y = io[IO_Y : IO_Y + n]
    cmd = io[IO_CMD : IO_CMD + 4]
    gain = io[IO_GAIN : IO_GAIN + 4]
    wrench = io[IO_WRENCH : IO_WRENCH + 6]
    atol = io[IO_ATOL : IO_ATOL + n]
    o = IO_LATCH
    latch = io[o : o + 4 * nw].reshape((4, nw))
    o += 4 * nw
    peaks = io[o : o + 8 * nw].reshape((4, nw, 2))
    o += 8 * nw
    peak_total = io[o : o + 1]
    o += 1
    events = io[o : o + 8 * nw].reshape((4, nw, 2))
    w = 0
    vec = work[w : w + 8 * n].reshape((8, n))
    w += 8 * n
    mat = work[w : w + 2 * n * n].reshape((2, n, n))
    w += 2 * n * n
    dwork = work[w : w + 8 * nw].reshape((2, 4, nw))
    w += 8 * nw
    contacts = work[w : w + 24 * nw].reshape((4, nw, 6))
    for j in range(4):
        for k in range(nw):
            peaks[j, k, 0] = 0.0
            peaks[j, k, 1] = 0.0
    peak_total[0] = 0.0
    io[IO_H] = advance(
        y, io[IO_T0], io[IO_T1], io[IO_H], cmd, gain, wrench, unflatten(model), walls, latch,
        io[IO_RTOL], atol, io[IO_H_MAX], io[IO_ONSET_TOL], peaks, peak_total, events, stats,
        vec, mat, piv, dwork, contacts,
    )  # fmt: skip
    touched = 0.0
    for j in range(4):
        for k in range(nw):
            if (
                latch[j, k] > 0.0
                or events[j, k, 0] == events[j, k, 0]
                or (events[j, k, 1] == events[j, k, 1])
            ):
                touched = 1.0
    io[IO_TOUCHED] = touched
