"""The bumper–wall contact model of §2.2: geometry, normal force, friction, energy."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from sitl.physics.contact import bumper_geometry, contact_force
from sitl.rotations import quat_from_euler, quat_rotate
from sitl.simulator import IntegratorSettings, Simulator, Wall


def _brute_force(vehicle, j, pos, q, e_n, c, n=200_000):
    """Deepest point of circle j by sampling β, from (2.15) directly."""
    _normals, u, w = vehicle.bumper_frames()
    beta = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    pts_body = (
        vehicle.bumper_centre[j]
        + vehicle.bumper_radius * np.cos(beta)[:, None] * u[j]
        + vehicle.bumper_radius * np.sin(beta)[:, None] * w[j]
    )
    pts = np.array([quat_rotate(q, p) for p in pts_body[:: n // 2000]])  # coarse first
    depth = c - pts @ e_n
    k = int(np.argmax(depth)) * (n // 2000)
    # refine around the coarse maximum
    fine = np.arange(k - n // 1000, k + n // 1000) % n
    pts = np.array([quat_rotate(q, pts_body[i]) for i in fine]) + pos
    depth = c - pts @ e_n
    i = int(np.argmax(depth))
    return depth[i], pts[i]


@pytest.mark.parametrize("seed", range(6))
def test_closed_form_contact_point_matches_sampling(navi, seed):
    rng = np.random.default_rng(seed)
    m = navi.model_arrays()
    q = quat_from_euler(*rng.uniform(-1.2, 1.2, 3))
    pos = rng.uniform(-0.2, 0.2, 3)
    e_n = rng.normal(size=3)
    e_n /= np.linalg.norm(e_n)  # walls of any orientation, not only the YZ plane
    c = float(rng.uniform(-0.3, 0.3))
    for j in range(4):
        delta, r_c = bumper_geometry(m, j, tuple(pos), tuple(q), tuple(e_n), c)
        depth_bf, p_bf = _brute_force(navi, j, pos, q, e_n, c)
        assert abs(delta - depth_bf) < 1e-9
        p_c = pos + quat_rotate(q, np.array(r_c))
        assert np.linalg.norm(p_c - p_bf) < 2e-5  # sampling step is 4 µm along the rim


def test_contact_point_level_with_cm_at_thesis_inclination(navi):
    """§3.2: the contact point is level with the CM at ζ = 8.4° for ψ = 0° (our geometry)."""
    from scipy.optimize import brentq

    from sitl.scenario import CollisionScenario

    m = navi.model_arrays()
    e_n = (-1.0, 0.0, 0.0)

    def height_of_contact(zeta_deg, psi_deg):
        q = quat_from_euler(*CollisionScenario(zeta_deg, 1.0, psi_deg).attitude())
        best = max(
            (bumper_geometry(m, j, (0.0, 0.0, 0.0), tuple(q), e_n, -1.0) for j in range(4)),
            key=lambda d: d[0],
        )
        return quat_rotate(q, np.array(best[1]))[2]  # NED z of the contact point from the CM

    zeta0 = brentq(lambda z: height_of_contact(z, 0.0), -20.0, 30.0)
    assert abs(zeta0 - 8.4) < 0.1


def _force(vehicle, delta, v_body, w_body=(0.0, 0.0, 0.0), v_i=1.0):
    """Contact force of a level vehicle against the thesis wall (e_N = −X, so e_N,body = −x)."""
    m = vehicle.model_arrays()
    r_c = (0.26, 0.0, -0.03)
    return contact_force(m, r_c, tuple(v_body), tuple(w_body), (-1.0, 0.0, 0.0), delta, v_i)


def test_normal_force_is_continuous_at_zero_penetration(navi):
    for rate in (-2.0, 0.0, 2.0):
        f_n, _, _ = _force(navi, 1e-14, (rate, 0.0, 0.0))
        assert 0.0 <= f_n < 1e-6
    f_small, _, _ = _force(navi, 1e-6, (1.0, 0.0, 0.0))
    assert f_small < 372.0 * (1e-6) ** 0.66 * 1.5


def test_normal_force_never_pulls(navi):
    # Bumper springing back (δ̇ ≪ 0) faster than the damping allows: F_n held at zero.
    f_n, delta_dot, _ = _force(navi, 0.01, (-50.0, 0.0, 0.0), v_i=0.5)
    assert delta_dot < 0 and f_n == 0.0


def test_hunt_crossley_static_term(navi):
    """At δ̇ = 0 the normal force is k δ^n (2.10)."""
    f_n, delta_dot, f = _force(navi, 0.02, (0.0, 0.0, 0.0))
    assert delta_dot == 0.0
    assert f_n == pytest.approx(372.0 * 0.02**0.66, rel=1e-12)
    np.testing.assert_allclose(f, (-f_n, 0.0, 0.0), atol=1e-12)


@pytest.mark.parametrize("slide", [(0.0, 0.3, 0.0), (0.0, -0.2, 0.5), (0.0, 0.0, -1e-5)])
def test_friction_opposes_sliding(navi, slide):
    f_n, _, f = _force(navi, 0.02, slide)
    f_t = np.array(f) - np.array([-f_n, 0.0, 0.0])
    v_t = np.array(slide)
    assert f_t @ v_t < 0
    np.testing.assert_allclose(np.cross(f_t, v_t), 0.0, atol=1e-12)  # antiparallel
    speed = np.linalg.norm(v_t)
    expected = navi.mu_c * f_n * min(1.0, speed / navi.v_th)  # (2.13)–(2.14)
    assert np.linalg.norm(f_t) == pytest.approx(expected, rel=1e-9)


def _bounce(vehicle, restitution, zeta_deg=8.42, speed=1.0):
    """A rotor-off, gravity-free vehicle thrown at the wall; returns (KE before, after, sim)."""
    v = dataclasses.replace(vehicle, restitution=restitution, mu_c=0.0)
    sim = Simulator(v, walls=[Wall.thesis()])
    sim.model = sim.model._replace(gravity=0.0)
    q = quat_from_euler(0.0, -math.radians(zeta_deg), 0.0)
    sim.reset(position=(0.0, 0.0, -2.0), quaternion=q, rotor_speeds=np.zeros(4))
    clearance = sim.contact_state()[:, 0, 0].max()
    sim.reset(
        position=(-(clearance + 1e-3), 0.0, -2.0),
        quaternion=q,
        velocity_ned=(speed, 0.0, 0.0),
        rotor_speeds=np.zeros(4),
    )

    def kinetic():
        w, vb = sim.body_rates, sim.body_velocity
        return 0.5 * v.mass * vb @ vb + 0.5 * w @ v.inertia @ w

    k0 = kinetic()
    for _ in range(100):
        sim.step(0.002, np.zeros(4))
    assert sim.contacts and not sim.in_contact().any()
    return k0, kinetic(), sim


def test_elastic_contact_returns_the_kinetic_energy(navi):
    k0, k1, _ = _bounce(navi, 1.0)
    assert abs(k1 / k0 - 1.0) < 1e-4
    k0, k1, _ = _bounce(navi, 1.0, zeta_deg=-10.0)  # off-centre: energy goes into rotation too
    assert abs(k1 / k0 - 1.0) < 1e-4


def test_restitution_of_a_central_impact_matches_e(navi):
    """Herbert–McWhannell (2.11) makes the rebound speed ratio close to e for e near 1."""
    _, _, sim = _bounce(navi, 0.9)
    assert -sim.velocity[0] == pytest.approx(0.9, abs=0.01)
    energies = [k1 / k0 for k0, k1, _ in (_bounce(navi, e) for e in (1.0, 0.9, 0.7, 0.5))]
    assert all(a > b for a, b in itertools.pairwise(energies))


def test_latched_impact_speed_is_the_onset_rate(navi):
    _, _, sim = _bounce(navi, 0.9, speed=1.3)
    for c in sim.contacts:
        assert c.v_i == pytest.approx(1.3, rel=1e-3)  # v_i is δ̇ at onset, not later


def test_integration_converges(navi, controllers):
    """Tightening every tolerance tenfold changes peak deflection and force by < 1%."""
    from sitl.scenario import CollisionScenario
    from sitl.trial import run_trial

    sc = CollisionScenario(zeta_deg=-25.0, speed=2.0, psi_deg=45.0, duration=0.3)
    base = IntegratorSettings()
    a = run_trial(navi, sc, controllers, settings=base).summary
    b = run_trial(navi, sc, controllers, settings=base.tightened(10.0)).summary
    for key in ("delta_init", "peak_normal_force_bumper", "first_contact_duration"):
        assert abs(a[key] / b[key] - 1.0) < 0.01, key
