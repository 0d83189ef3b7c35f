"""Walls of any orientation, several walls, and plug-in effects."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.effects import Effect, RotorShutoffOnContact
from sitl.rotations import quat_from_euler, quat_multiply, quat_rotate, quat_rotate_inv
from sitl.simulator import Simulator, Wall


def _throw(vehicle, walls, position, velocity, q, steps=60):
    sim = Simulator(vehicle, walls=walls)
    sim.model = sim.model._replace(gravity=0.0)
    sim.reset(position=position, velocity_ned=velocity, quaternion=q, rotor_speeds=np.zeros(4))
    for _ in range(steps):
        sim.step(0.002, np.zeros(4))
    return sim


def test_response_is_invariant_to_rotating_the_world_about_the_vertical(navi):
    """The same collision with the wall and the vehicle turned 70° about the vertical."""
    q0 = quat_from_euler(0.1, -0.2, 0.3)
    a = _throw(navi, [Wall.thesis(0.3)], (0.0, 0.0, -2.0), (1.5, 0.2, 0.0), q0)
    yaw = math.radians(70.0)
    rz = quat_from_euler(0.0, 0.0, yaw)
    wall = Wall.through(quat_rotate(rz, [0.3, 0.0, 0.0]), quat_rotate(rz, [-1.0, 0.0, 0.0]))
    b = _throw(
        navi, [wall], (0.0, 0.0, -2.0), quat_rotate(rz, [1.5, 0.2, 0.0]), quat_multiply(rz, q0)
    )
    assert len(a.contacts) == len(b.contacts) > 0
    for ca, cb in zip(a.contacts, b.contacts, strict=True):
        assert ca.bumper == cb.bumper
        assert cb.peak_deflection == pytest.approx(ca.peak_deflection, rel=1e-4)
        assert cb.peak_normal_force == pytest.approx(ca.peak_normal_force, rel=1e-4)
    np.testing.assert_allclose(b.body_rates, a.body_rates, atol=1e-3)  # integrator tolerance
    np.testing.assert_allclose(quat_rotate_inv(rz, b.velocity), a.velocity, atol=1e-3)


def test_two_walls_in_a_corner_are_both_hit(navi):
    walls = [Wall.thesis(0.3), Wall.through((0.0, 0.3, 0.0), (0.0, -1.0, 0.0))]
    q = quat_from_euler(0.0, 0.0, math.radians(45.0))  # bumper 1 points into the corner
    sim = _throw(navi, walls, (0.0, 0.0, -2.0), (1.0, 1.0, 0.0), q)
    touched = {c.wall for c in sim.contacts}
    assert touched == {0, 1}
    v = sim.velocity
    assert v[0] < 0.0 and v[1] < 0.0  # bounced out of the corner


def test_wall_normal_must_be_nonzero():
    with pytest.raises(ValueError, match="non-zero"):
        Wall.through((0, 0, 0), (0, 0, 0))


class _Push(Effect):
    """A constant force north, in NED, turned into the body frame each sample."""

    def wrench(self, snap):
        return quat_rotate_inv(snap.quaternion, [2.0, 0.0, 0.0]), np.zeros(3)


def test_wrench_effect_adds_its_force(navi):
    sim = Simulator(navi, walls=[], effects=[_Push()])
    sim.reset(quaternion=quat_from_euler(0.0, 0.0, 0.7), rotor_speeds=np.zeros(4))
    sim.step(0.01, np.zeros(4))
    a, _ = sim.acceleration()
    np.testing.assert_allclose(a, [2.0 / navi.mass, 0.0, 9.80665], atol=1e-9)


class _PushNoBase:
    """The same push as a plain object with every hook (the EffectHooks protocol)."""

    rate = None

    def wrench(self, snap):
        return quat_rotate_inv(snap.quaternion, [2.0, 0.0, 0.0]), np.zeros(3)

    def thrust_gain(self, snap):
        return None

    def motor_command(self, snap, cmd):
        return cmd

    def imu(self, snap, sample, rng):
        return sample

    def estimate(self, snap, q, rates):
        return q, rates

    def contact_law(self, snap):
        return None

    def plant(self, model):
        return model


def test_any_object_with_the_hooks_is_an_effect_and_one_without_is_refused(navi):
    sims = [Simulator(navi, walls=[], effects=[e]) for e in (_Push(), _PushNoBase())]
    for sim in sims:
        sim.reset(quaternion=quat_from_euler(0.0, 0.0, 0.7), rotor_speeds=np.zeros(4))
        sim.step(0.01, np.zeros(4))
    np.testing.assert_array_equal(sims[0].y, sims[1].y)

    class Partial:
        rate = None

        def wrench(self, snap):
            return None

    with pytest.raises(TypeError, match="effect Partial lacks thrust_gain, motor_command"):
        Simulator(navi, walls=[], effects=[Partial()])


class _HalfThrust(Effect):
    def thrust_gain(self, snap):
        return np.full(4, 0.5)


def test_thrust_gain_effect_scales_rotor_thrust(navi):
    sim = Simulator(navi, walls=[], effects=[_HalfThrust()])
    sim.reset()  # hover rotor speeds: half of the weight is carried
    sim.step(0.001, np.full(4, navi.hover_speed))
    a, _ = sim.acceleration()
    assert a[2] == pytest.approx(9.80665 / 2, rel=1e-3)


def test_rotor_shutoff_after_first_contact(navi):
    shutoff = RotorShutoffOnContact((0.02, 0.02, 0.04, 0.04))
    sim = Simulator(navi, walls=[Wall.thesis(0.3)], effects=[shutoff])
    sim.reset(position=(0.0, 0.0, -2.0), velocity_ned=(1.5, 0.0, 0.0))
    cmd = np.full(4, navi.hover_speed)
    for _ in range(40):
        sim.step(0.005, cmd)
        if sim.contacts:
            break
    assert sim.contacts
    for _ in range(40):  # 0.2 s: 10 time constants of rotors 1-2, 5 of 3-4
        sim.step(0.005, cmd)
    assert sim.rotor_speeds[:2].max() < 1e-3 * navi.hover_speed
    assert sim.rotor_speeds[2:].max() < 1e-2 * navi.hover_speed


def test_effect_rate_splits_the_step(navi):
    calls = []

    class Sampler(Effect):
        rate = 1000.0

        def wrench(self, snap):
            calls.append(snap.t)
            return None

    sim = Simulator(navi, walls=[], effects=[Sampler()])
    sim.reset()
    sim.step(0.005, np.full(4, navi.hover_speed))
    np.testing.assert_allclose(calls, [0.0, 0.001, 0.002, 0.003, 0.004], atol=1e-12)
