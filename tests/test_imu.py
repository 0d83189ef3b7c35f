"""IMU model (5.7)–(5.8) and its noise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sitl.rotations import quat_from_euler, quat_rotate_inv
from sitl.sensors.imu import Imu
from sitl.simulator import Simulator


def test_free_fall_reads_zero_specific_force(navi):
    """An accelerometer measures specific force: a thrust-free vehicle falls and reads 0."""
    sim = Simulator(navi, walls=[])
    sim.reset(quaternion=quat_from_euler(0.2, -0.3, 1.0), rotor_speeds=np.zeros(4))
    sim.step(0.1, np.zeros(4))
    assert sim.velocity[2] > 0.9  # it is falling
    np.testing.assert_allclose(Imu(navi.imu, noise=False).true_specific_force(sim), 0, atol=1e-9)


def test_hover_reads_thrust_per_mass(navi, controllers):
    from sitl.control.autopilot import Autopilot

    sim = Simulator(navi, walls=[])
    pilot = Autopilot(sim, controllers)
    sim.reset(position=(0.0, 0.0, -2.0))
    for _ in range(600):
        sim.step(0.005, pilot.update())
    a = Imu(navi.imu, noise=False).true_specific_force(sim)
    np.testing.assert_allclose(a, quat_rotate_inv(sim.quaternion, [0, 0, -9.80665]), atol=2e-3)


def test_lever_arm_gives_centripetal_acceleration(navi):
    """(5.7): a sensor at r_S on a body spinning at ω about z reads −ω² r_S,xy (no gravity)."""
    sim = Simulator(dataclasses.replace(navi, k_t=0.0), walls=[])
    sim.model = sim.model._replace(gravity=0.0)
    sim.reset(body_rates=(0.0, 0.0, 10.0), rotor_speeds=np.zeros(4))
    imu = Imu(navi.imu, noise=False)
    a = imu.true_specific_force(sim)
    r = navi.imu.position
    # Products of inertia couple the axes slightly; the centripetal term dominates.
    np.testing.assert_allclose(a[:2], -100.0 * r[:2], rtol=0.02, atol=2e-3)


def test_noise_has_the_thesis_covariance_and_is_seeded(navi):
    sim = Simulator(navi, walls=[])
    sim.reset(position=(0.0, 0.0, -2.0))
    imu = Imu(navi.imu, seed=7)
    clean = Imu(navi.imu, noise=False).true_specific_force(sim)
    draws = np.array([imu.sample(sim).accel - clean for _ in range(20000)])
    np.testing.assert_allclose(np.cov(draws.T), navi.imu.accel_covariance, atol=0.15)
    assert abs(draws.mean(axis=0)).max() < 0.05
    again = Imu(navi.imu, seed=7)
    np.testing.assert_array_equal(again.sample(sim).accel - clean, draws[0])
    gyro = np.array([imu.sample(sim).gyro for _ in range(5000)])
    assert gyro.std(axis=0) == pytest.approx([navi.imu.gyro_noise_std] * 3, rel=0.05)


def test_trial_records_the_imu_at_200_hz_and_the_collision_spike(navi, controllers):
    """The accelerometer sees the wall: a horizontal spike of several g at first contact (§5.2)."""
    from sitl.scenario import CollisionScenario
    from sitl.trial import run_trial

    sc = CollisionScenario(5.0, 1.5, 10.0, duration=0.3)
    r = run_trial(navi, sc, controllers, imu=Imu(navi.imu, seed=3, noise=False))
    assert r.imu["seed"] == 3
    np.testing.assert_allclose(np.diff(r.imu["t"]), 0.005, atol=1e-12)
    start = r.summary["first_contact_time"]
    before = r.imu["t"] < start
    horizontal = np.hypot(r.imu["accel"][:, 0], r.imu["accel"][:, 1])
    assert horizontal[before].max() < 9.80665 and horizontal[~before].max() > 3 * 9.80665
    again = run_trial(navi, sc, controllers, imu=Imu(navi.imu, seed=3, noise=True))
    same = run_trial(navi, sc, controllers, imu=Imu(navi.imu, seed=3, noise=True))
    np.testing.assert_array_equal(again.imu["accel"], same.imu["accel"])  # seeded: repeatable
