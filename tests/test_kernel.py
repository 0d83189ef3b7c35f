"""The interpreted physics kernel (a real-time SITL's first seconds on a fresh install) computes
what the compiled one does, and the change-over between them happens between two steps."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from sitl import kernel
from sitl.control.autopilot import Autopilot
from sitl.control.gains import load_controllers
from sitl.scenario import load_scenario
from sitl.simulator import Simulator
from sitl.trial import run_trial
from sitl.vehicle import load_vehicle


@pytest.fixture
def restore_kernel():
    before = kernel.active
    yield
    kernel.use(before if before is not None else kernel.compiled())


def _hover(samples: int) -> np.ndarray:
    sim = Simulator(load_vehicle("navi"))
    pilot = Autopilot(sim, load_controllers())
    sim.reset(position=(0.0, 0.0, -2.0), velocity_ned=(0.3, -0.2, 0.1))
    out = []
    for _ in range(samples):
        sim.step(0.005, pilot.update())
        out.append(sim.y.copy())
    return np.array(out)


def test_interpreted_kernel_is_the_compiled_one_bit_for_bit(restore_kernel):
    kernel.use(kernel.compiled())
    hover = _hover(100)
    name, sc, _ = load_scenario("fig3-5")
    vehicle = load_vehicle(name)
    short = replace(sc, duration=0.05)  # the first impact: contact onset, sticking, release
    trial = run_trial(vehicle, short)
    kernel.use(kernel.interpreted())
    assert kernel.current().name == "interpreted"
    np.testing.assert_array_equal(_hover(100), hover)
    again = run_trial(vehicle, short)
    assert trial.contacts, "the check needs a contact"
    np.testing.assert_array_equal(again.position, trial.position)
    np.testing.assert_array_equal(again.rates, trial.rates)
    np.testing.assert_array_equal(again.normal_force, trial.normal_force)
    assert again.integrator == trial.integrator


def test_interpreted_kernel_leaves_the_compiled_modules_in_place(restore_kernel):
    from sitl.physics import integrator

    before = integrator.advance_io
    kernel.interpreted()
    from sitl.physics import integrator as after

    assert after.advance_io is before
    assert hasattr(before, "py_func"), "the compiled module keeps numba's dispatcher"


def test_background_compile_changes_over_between_steps(restore_kernel):
    compile_ = kernel.BackgroundCompile()
    try:
        assert kernel.current().name == "interpreted"
        sim = Simulator(load_vehicle("navi"))
        pilot = Autopilot(sim, load_controllers())
        sim.reset(position=(0.0, 0.0, -2.0))
        deadline = time.monotonic() + 300.0
        names = []
        while compile_.poll() not in ("compiled", "failed") and time.monotonic() < deadline:
            sim.step(0.005, pilot.update())
            names.append(kernel.current().name)
        assert compile_.state == "compiled", compile_.error
        sim.step(0.005, pilot.update())
        assert kernel.current().name == "compiled"
        assert names and names[0] == "interpreted"
        assert abs(sim.y[2] + 2.0) < 0.05, "the hover went on across the change-over"
    finally:
        compile_.close()
