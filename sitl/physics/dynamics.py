"""Right-hand side of the contact-dynamics model, (2.1)–(2.8) with the contact of (2.24)–(2.27).

Frames: NED inertial, FRD body, so gravity is ``+g`` along inertial z and thrust acts along body
``−z`` (the thesis writes ENU; ../shared/thesis-notes.md). Attitude kinematics (2.4) are written
for the Hamilton body→NED quaternion as ``q̇ = ½ q ⊗ (0, ω)``, which is the same motion as the
thesis's ``−½ (0, ω) ⊗ q`` in its own quaternion convention.

Rotor spin and reaction torques. Rotor j spins about body +z with the sign
``s_j = (−1)^j`` (j = 1..4), as (2.8) implies and §2.1 states: rotors 1 and 3 turn
counter-clockwise seen from above (about −z), 2 and 4 clockwise. The reaction of the drag
torque and of the spin-up torque on the body are then both ``−s_j (k_d Ω_j² + J_r Ω̇_j)`` about
body z. The thesis's (2.7) prints ``+k_d Σ(−1)^j Ω_j² − J_r Σ(−1)^j Ω̇_j``; the two terms
cannot both hold for one spin direction, so the signs here follow (2.8) and the text. This
is also PX4's quad-x layout (front right and rear left counter-clockwise).
"""

from __future__ import annotations

from numba import njit

from sitl.physics.contact import bumper_geometry_body, contact_force_law, impact_speed, law_factors
from sitl.physics.model import IO_CMD, IO_GAIN, IO_LATCH, IO_WRENCH, IO_Y, N_STATE, unflatten
from sitl.physics.quat import add, cross, dot, mat_vec, rotate, rotate_inv, row, scale, sub


@njit(cache=True, error_model="numpy")
def rotor_speed_rate(m, omega, omega_cmd):
    """Ω̇ of the first-order motor model, with the command clipped to the speed limits."""
    if m.motor_tau <= 0.0:
        return 0.0
    target = min(max(omega_cmd, m.omega_min), m.omega_max)
    return (target - omega) / m.motor_tau


@njit(cache=True, error_model="numpy")
def derivatives(y, cmd, thrust_gain, wrench, m, walls, latch, dy):
    """Write dy/dt of the state y (layout in sitl.physics.model) into ``dy``.

    Args:
        y: state (17,).
        cmd: commanded rotor speeds Ω_cmd (4,), rad/s.
        thrust_gain: per-rotor multiplier on k_t Ω² (4,), 1 for the thesis model.
        wrench: external force (0:3) and moment (3:6) on the CM, FRD, N and N·m.
        m: ModelArrays.
        walls: (n_walls, 4) rows (e_N, c), or (n_walls, 16) with each contact's law factors,
            see sitl.physics.contact.
        latch: (4, n_walls) latched v_i per bumper and wall, 0 where not in contact.
        dy: output (17,).
    """
    pos = (y[0], y[1], y[2])
    v = (y[3], y[4], y[5])
    q = (y[6], y[7], y[8], y[9])
    w = (y[10], y[11], y[12])

    f_g = rotate_inv(q, (0.0, 0.0, m.mass * m.gravity))  # (2.5) in NED: g is +z

    f_thrust = 0.0
    m_thrust = (0.0, 0.0, 0.0)
    yaw_reaction = 0.0
    spin_momentum = 0.0  # Σ s_j Ω_j, for the gyroscopic moment (2.8)
    for j in range(4):
        om = y[13 + j]
        om_dot = rotor_speed_rate(m, om, cmd[j])
        dy[13 + j] = om_dot
        f_j = thrust_gain[j] * m.k_t * om * om  # (2.6), magnitude along −z
        f_thrust += f_j
        m_thrust = add(m_thrust, cross(row(m.rotor_pos, j), (0.0, 0.0, -f_j)))  # Σ r_Tj × F_Tj
        s_j = m.rotor_spin[j]
        yaw_reaction -= s_j * (m.k_d * om * om + m.j_r * om_dot)  # (2.7), see module docstring
        spin_momentum += s_j * om

    m_gyro = (-w[1] * m.j_r * spin_momentum, w[0] * m.j_r * spin_momentum, 0.0)  # (2.8)

    f_c = (0.0, 0.0, 0.0)
    m_c = (0.0, 0.0, 0.0)
    for k in range(walls.shape[0]):
        e_n = (walls[k, 0], walls[k, 1], walls[k, 2])
        e_nb = rotate_inv(q, e_n)
        clearance_cm = walls[k, 3] - dot(e_n, pos)
        for j in range(4):
            delta, r_c = bumper_geometry_body(m, j, clearance_cm, e_nb)
            if delta <= 0.0:
                continue
            v_i = latch[j, k]
            if v_i <= 0.0:
                # Within the step in which contact begins: use the current rate; the step is
                # then cut so that the latch happens within a few micrometres of δ = 0.
                dd = -dot(add(v, cross(w, r_c)), e_nb)
                v_i = impact_speed(m, dd)
            kf, nf, muf = law_factors(walls, k, j)
            _, _, f_cj = contact_force_law(m, r_c, v, w, e_nb, delta, v_i, kf, nf, muf)  # (2.24)
            f_c = add(f_c, f_cj)  # (2.26)
            m_c = add(m_c, cross(r_c, f_cj))  # (2.25), (2.27)

    force = (
        f_g[0] + f_c[0] + wrench[0],
        f_g[1] + f_c[1] + wrench[1],
        f_g[2] + f_c[2] + wrench[2] - f_thrust,
    )
    # (2.1): m v̇ + m ω×v = F
    wxv = cross(w, v)
    for i in range(3):
        dy[3 + i] = force[i] / m.mass - wxv[i]
    # (2.2): I ω̇ = −ω×Iω + Σ r_Tj×F_Tj + M_T + M_Ω + M_C
    iw = mat_vec(m.inertia, w)
    gyro_body = cross(w, iw)
    moment = (
        -gyro_body[0] + m_thrust[0] + m_gyro[0] + m_c[0] + wrench[3],
        -gyro_body[1] + m_thrust[1] + m_gyro[1] + m_c[1] + wrench[4],
        -gyro_body[2] + m_thrust[2] + yaw_reaction + m_c[2] + wrench[5],
    )
    w_dot = mat_vec(m.inertia_inv, moment)
    for i in range(3):
        dy[10 + i] = w_dot[i]
    # (2.3): ṗ = q ⊙ v
    p_dot = rotate(q, v)
    for i in range(3):
        dy[i] = p_dot[i]
    # (2.4): q̇ = ½ q ⊗ (0, ω)
    dy[6] = 0.5 * (-q[1] * w[0] - q[2] * w[1] - q[3] * w[2])
    dy[7] = 0.5 * (q[0] * w[0] + q[2] * w[2] - q[3] * w[1])
    dy[8] = 0.5 * (q[0] * w[1] + q[3] * w[0] - q[1] * w[2])
    dy[9] = 0.5 * (q[0] * w[2] + q[1] * w[1] - q[2] * w[0])


@njit(cache=True, error_model="numpy")
def contact_outputs(y, m, walls, latch, out):
    """Per bumper and wall: δ (m), δ̇ (m/s), F_n (N) and the friction force in NED (N).

    ``out`` is (4, n_walls, 6): δ, δ̇, F_n, F_f,x, F_f,y, F_f,z. Bumpers not touching a wall get
    their (negative) clearance as δ and zeros elsewhere.
    """
    pos = (y[0], y[1], y[2])
    v = (y[3], y[4], y[5])
    q = (y[6], y[7], y[8], y[9])
    w = (y[10], y[11], y[12])
    for k in range(walls.shape[0]):
        e_n = (walls[k, 0], walls[k, 1], walls[k, 2])
        e_nb = rotate_inv(q, e_n)
        clearance_cm = walls[k, 3] - dot(e_n, pos)
        for j in range(4):
            delta, r_c = bumper_geometry_body(m, j, clearance_cm, e_nb)
            out[j, k, 0] = delta
            for i in range(1, 6):
                out[j, k, i] = 0.0
            if delta <= 0.0:
                continue
            v_i = latch[j, k]
            if v_i <= 0.0:
                v_i = impact_speed(m, -dot(add(v, cross(w, r_c)), e_nb))
            kf, nf, muf = law_factors(walls, k, j)
            f_n, dd, f_cj = contact_force_law(m, r_c, v, w, e_nb, delta, v_i, kf, nf, muf)
            f_f = rotate(q, sub(f_cj, scale(f_n, e_nb)))  # friction alone, in NED
            out[j, k, 1] = dd
            out[j, k, 2] = f_n
            out[j, k, 3] = f_f[0]
            out[j, k, 4] = f_f[1]
            out[j, k, 5] = f_f[2]


@njit(cache=True, error_model="numpy")
def io_state(io, nw):
    """The state, inputs and latches in the kernel's in/out array (sitl.physics.model IO_*)."""
    y = io[IO_Y : IO_Y + N_STATE]
    cmd = io[IO_CMD : IO_CMD + 4]
    gain = io[IO_GAIN : IO_GAIN + 4]
    wrench = io[IO_WRENCH : IO_WRENCH + 6]
    latch = io[IO_LATCH : IO_LATCH + 4 * nw].reshape((4, nw))
    return y, cmd, gain, wrench, latch


@njit(cache=True, error_model="numpy")
def derivatives_io(io, model, walls, dy):
    """:func:`derivatives` at the state and inputs of the in/out array, the model flattened."""
    y, cmd, gain, wrench, latch = io_state(io, walls.shape[0])
    derivatives(y, cmd, gain, wrench, unflatten(model), walls, latch, dy)


@njit(cache=True, error_model="numpy")
def contact_outputs_io(io, model, walls, out):
    """:func:`contact_outputs` at the state of the in/out array, the model flattened."""
    y, _, _, _, latch = io_state(io, walls.shape[0])
    contact_outputs(y, unflatten(model), walls, latch, out)
