"""The simulator's read-only named view of its state (sitl.state.StateView)."""

from __future__ import annotations

import numpy as np
import pytest

from sitl.rotations import quat_from_euler
from sitl.simulator import Simulator, Wall


@pytest.fixture
def sim(navi):
    s = Simulator(navi, walls=[Wall.thesis(5.0)])
    s.reset(position=(0.1, -0.2, -1.5), velocity_ned=(1.0, 0.5, -0.2),
            quaternion=quat_from_euler(0.1, -0.05, 0.4), body_rates=(0.3, -0.2, 0.1))  # fmt: skip
    return s


def test_the_fields_are_the_simulators_state_and_follow_every_step(sim):
    view = sim.state
    for _ in range(3):
        assert np.array_equal(view.position, sim.position)
        assert np.array_equal(view.body_velocity, sim.body_velocity)
        assert np.array_equal(view.velocity, sim.velocity)
        assert np.array_equal(view.quaternion, sim.quaternion)
        assert np.array_equal(view.body_rates, sim.body_rates)
        assert np.array_equal(view.rotor_speeds, sim.rotor_speeds)
        before = view.position.copy()
        sim.step(0.005, sim.vehicle.hover_speed * np.ones(4))
        assert not np.array_equal(view.position, before)  # the view is live, not a copy


@pytest.mark.parametrize(
    "field", ["position", "body_velocity", "quaternion", "body_rates", "rotor_speeds"]
)
def test_a_reader_cannot_write_the_state(sim, field):
    before = sim.y.copy()
    with pytest.raises(ValueError, match="read-only"):
        getattr(sim.state, field)[0] = 0.0
    with pytest.raises(AttributeError):
        setattr(sim.state, field, np.zeros(3))
    assert np.array_equal(sim.y, before)
