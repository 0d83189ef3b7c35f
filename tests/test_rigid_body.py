"""Physics invariants of the rigid body and rotor model, (2.1)–(2.8)."""

from __future__ import annotations

import dataclasses

import numpy as np

from sitl.rotations import quat_from_euler, rotation_matrix
from sitl.simulator import IntegratorSettings, Simulator


def _free_body(vehicle, rotor_speeds):
    """No walls, no gravity, rotors that spin but give neither thrust nor drag torque."""
    v = dataclasses.replace(vehicle, k_t=0.0, k_d=0.0)
    sim = Simulator(v, walls=[], settings=IntegratorSettings().tightened(1000.0))
    sim.model = sim.model._replace(gravity=0.0)
    sim.reset(
        quaternion=quat_from_euler(0.3, -0.2, 1.0),
        body_rates=(3.0, -1.0, 2.0),
        rotor_speeds=rotor_speeds,
    )
    return sim


def _angular_momentum(sim):
    """Total angular momentum about the CM in NED: body plus rotors (N·m·s)."""
    v = sim.vehicle
    h_body = v.inertia @ sim.body_rates
    h_rotors = np.array([0.0, 0.0, v.j_r * float(v.rotor_spin @ sim.rotor_speeds)])
    return rotation_matrix(sim.quaternion) @ (h_body + h_rotors)


def test_free_rotation_keeps_energy_and_angular_momentum(navi):
    sim = _free_body(navi, np.zeros(4))
    energy0 = 0.5 * sim.body_rates @ navi.inertia @ sim.body_rates
    h0 = _angular_momentum(sim)
    for _ in range(400):  # 2 s of tumbling with the full (non-diagonal) inertia
        sim.step(0.005, np.zeros(4))
    energy = 0.5 * sim.body_rates @ navi.inertia @ sim.body_rates
    assert abs(energy / energy0 - 1.0) < 1e-5
    np.testing.assert_allclose(_angular_momentum(sim), h0, rtol=0, atol=1e-5 * np.linalg.norm(h0))
    assert abs(np.linalg.norm(sim.quaternion) - 1.0) < 1e-12


def test_gyroscopic_moment_conserves_total_angular_momentum(navi):
    """With unbalanced spinning rotors the body precesses; body + rotor momentum is conserved
    only if (2.8)'s gyroscopic moment has the sign of the rotors' spin directions."""
    speeds = np.array([800.0, 100.0, 800.0, 100.0])  # net rotor momentum along −z
    sim = _free_body(navi, speeds)
    h0 = _angular_momentum(sim)
    body_only0 = rotation_matrix(sim.quaternion) @ (navi.inertia @ sim.body_rates)
    for _ in range(400):
        sim.step(0.005, speeds)
    h = _angular_momentum(sim)
    np.testing.assert_allclose(h, h0, rtol=0, atol=1e-5 * np.linalg.norm(h0))
    body_only = rotation_matrix(sim.quaternion) @ (navi.inertia @ sim.body_rates)
    assert np.linalg.norm(body_only - body_only0) > 1e-3  # the rotors really did exchange momentum


def test_free_fall_accelerates_at_g(navi):
    sim = Simulator(navi, walls=[])
    sim.reset(position=(0.0, 0.0, -10.0), rotor_speeds=np.zeros(4))
    for _ in range(100):
        sim.step(0.005, np.zeros(4))
    t = sim.t
    assert abs(sim.position[2] - (-10.0 + 0.5 * 9.80665 * t * t)) < 1e-6
    assert abs(sim.velocity[2] - 9.80665 * t) < 1e-6


def test_hover_thrust_balances_gravity(navi, controllers):
    """Closed loop at 200 Hz: the autopilot settles at the altitude setpoint with the rotors
    carrying exactly the weight, and stays there."""
    from sitl.control.autopilot import Autopilot

    sim = Simulator(navi, walls=[])
    pilot = Autopilot(sim, controllers)
    sim.reset(position=(0.0, 0.0, -controllers.altitude_setpoint))
    for _ in range(1000):
        sim.step(0.005, pilot.update())
    thrust = navi.k_t * np.sum(sim.rotor_speeds**2)
    assert abs(thrust - navi.mass * 9.80665) < 1e-3 * navi.mass * 9.80665
    assert abs(sim.position[2] + controllers.altitude_setpoint) < 1e-3
    assert np.linalg.norm(sim.body_rates) < 1e-3
    a, w_dot = sim.acceleration()
    assert np.linalg.norm(a) < 1e-3 and np.linalg.norm(w_dot) < 1e-2


def test_first_order_motor_lags_the_command(navi):
    tau = 0.02
    v = dataclasses.replace(navi, motor_tau=tau)
    sim = Simulator(v, walls=[])
    sim.reset(position=(0.0, 0.0, -10.0), rotor_speeds=np.full(4, 400.0))
    sim.step(tau, np.full(4, 600.0))
    expected = 600.0 - 200.0 * np.exp(-1.0)
    np.testing.assert_allclose(sim.rotor_speeds, expected, rtol=1e-4)
    sim.step(1.0, np.full(4, 5000.0))  # above speed_max: clipped
    np.testing.assert_allclose(sim.rotor_speeds, v.omega_max, rtol=1e-6)
