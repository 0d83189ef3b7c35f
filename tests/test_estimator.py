"""The SITL autopilot flying on its estimate (sitl.sensors.estimator), as PX4 flies on EKF2's.

With noise on, the controllers see the noise through the estimate, so two seeds fly two
trajectories; on the true state (the thesis's perfect estimation) they fly one. In hover the
attitude estimate stays within a few tenths of a degree of the truth, where EKF2 is in hover.
"""

from __future__ import annotations

import numpy as np
import pytest

from sitl.control.gains import load_controllers
from sitl.sensors.estimator import SCHEMA, load_estimator_params
from sitl.server.server import ServerOptions, SitlServer
from sitl.server.sitl_scenario import load_sitl_scenario
from sitl.vehicle import load_vehicle

HOVER = 4.0  # s of simulated hover


def hover(seed: int, estimate: bool):
    sc = load_sitl_scenario("experiment")
    sc.target = None  # hover at the start point, no target into the wall
    opts = ServerOptions(endpoints=(), clock="free", quiet=True, noise=True, estimate=estimate,
                         seed=seed)  # fmt: skip
    server = SitlServer(load_vehicle(sc.vehicle), load_controllers(), sc, opts)
    positions, attitude_error, position_error = [], [], []
    while server.sim.t < HOVER - 1e-9:
        server.step()
        positions.append(server.sim.y[0:3].copy())
        if server.estimator is not None:
            q_true, q_est = server.sim.y[6:10], server.estimator.q
            angle = 2.0 * np.arccos(min(1.0, abs(float(np.dot(q_true, q_est)))))
            attitude_error.append(np.degrees(angle))
            position_error.append(np.linalg.norm(server.estimator.position - server.sim.y[0:3]))
    return np.array(positions), np.array(attitude_error), np.array(position_error)


@pytest.fixture(scope="module")
def flights():
    return {(seed, est): hover(seed, est) for seed in (1, 2) for est in (True, False)}


def test_noise_changes_the_trajectory_only_through_the_estimate(flights):
    on_truth_1, on_truth_2 = flights[(1, False)][0], flights[(2, False)][0]
    assert np.array_equal(on_truth_1, on_truth_2)  # perfect estimation: the noise is not seen
    on_estimate_1, on_estimate_2 = flights[(1, True)][0], flights[(2, True)][0]
    differ = np.max(np.linalg.norm(on_estimate_1 - on_estimate_2, axis=1))
    assert differ > 1e-3  # m: each seed flies its own trajectory
    # and both still hover where they should (within 5 cm of the start point)
    start = np.asarray(load_sitl_scenario("experiment").start)
    for flight in (on_estimate_1, on_estimate_2):
        assert np.max(np.linalg.norm(flight[200:] - start, axis=1)) < 0.05


def test_hover_attitude_error_is_within_a_few_tenths_of_a_degree(flights):
    for seed in (1, 2):
        _, attitude_error, position_error = flights[(seed, True)]
        settled = attitude_error[200:]  # after the first second
        rms = float(np.sqrt(np.mean(settled**2)))
        assert rms < 0.3, f"seed {seed}: attitude error RMS {rms:.2f}°"
        assert settled.max() < 0.6
        assert np.max(position_error[200:]) < 0.01  # m, from 2 mm motion capture


def test_estimator_parameters_are_validated(tmp_path):
    assert set(SCHEMA) == set(vars(load_estimator_params()))
    bad = tmp_path / "estimator.toml"
    bad.write_text(
        "tilt_gain = -1.0\nyaw_gain = 0.5\nbias_gain = 0.002\naccel_gate = 0.1\n"
        "position_std = 0.002\nyaw_std = 0.002\naccel_std = 1.5\n"
    )
    from sitl.paramfile import ParamError

    with pytest.raises(ParamError, match="tilt_gain"):
        load_estimator_params(bad)


def test_estimator_status_reports_the_estimators_own_innovations():
    from sitl.server import telemetry

    for estimate in (True, False):
        sc = load_sitl_scenario("experiment")
        sc.target = None
        opts = ServerOptions(endpoints=(), clock="free", quiet=True, estimate=estimate, seed=3)
        server = SitlServer(load_vehicle(sc.vehicle), load_controllers(), sc, opts)
        ratios = []
        for _ in range(200):
            server.step()
            m = telemetry.build(server.mav, "ESTIMATOR_STATUS", server.view)
            ratios.append((m.pos_horiz_ratio, m.pos_vert_ratio, m.mag_ratio))
        if estimate:  # a consistent filter: its innovations pass their 5σ gates
            assert 0.0 < np.max(ratios) < 1.0 and 0.0 < m.pos_horiz_accuracy < 0.005
        else:  # perfect estimation: nothing to report
            assert np.max(ratios) == 0.0 and m.pos_horiz_accuracy == 0.0


def test_a_reset_in_flight_starts_the_filter_settled():
    """A scenario starting in flight (crp gap's trials, 0.25 s before a collision): the reset
    state is the estimate at that sample, and the filter starts from its steady covariance, so
    the first position fixes' noise and the first prediction do not throw the velocity off."""
    from sitl.sensors.estimator import Estimator

    dt, g = 0.005, 9.80665
    est = Estimator(load_estimator_params(), g, dt, seed=3)
    v = np.array([2.25, -0.67, 0.06])  # m/s NED, level flight at 2.25 m/s
    p0 = np.array([0.64, 0.0, -2.0])
    est.reset(p0, v, (1.0, 0.0, 0.0, 0.0))
    specific_force = np.array([0.0, 0.0, -g])  # FRD, level unaccelerated flight
    errors = []
    for k in range(40):  # 0.2 s
        est.update(np.zeros(3), specific_force, p0 + v * k * dt, 0.0)
        errors.append(np.linalg.norm(est.velocity - v))
    assert errors[0] == 0.0  # the reset's own sample: nothing to predict yet
    # the steady-state velocity σ is ~2.4 cm/s per axis: never the metres per second that a
    # boot-time (1 m/s)² uncertainty lets 2 mm position noise cause
    assert max(errors) < 0.15
    cov = est._steady_covariance()
    assert 0.005 < np.sqrt(cov[1, 1]) < 0.1 and np.sqrt(cov[0, 0]) < 0.002
