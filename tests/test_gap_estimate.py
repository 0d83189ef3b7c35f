"""crp gap's re-simulations fly on the autopilot's estimate, as the logs do: the estimator's
start, an IMU effect reaching the attitude loop, and the noise replicas' own seeds and starts.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from sitl.gap.diagnose import replica_seeds
from sitl.gap.events import first_contact
from sitl.gap.flightlog import from_messages, read_log
from sitl.gap.manifest import load_manifest
from sitl.gap.resim import resimulate, setup_for, start_error
from sitl.gap.synthetic import generate
from sitl.sensors.estimator import Estimator, load_estimator_params
from sitl.server.server import DT
from sitl.server.sitl_scenario import SitlScenario
from sitl.simulator import Wall
from sitl.studies.flight import fly


@pytest.fixture(scope="module")
def clean_setup(tmp_path_factory):
    """One noise-free trial (its autopilot on the estimate from exact sensors) and the
    re-simulation set-up of it without the companion, so that only the autopilot flies."""
    folder: Path = generate(tmp_path_factory.mktemp("clean1"), None, n=1, seed=5, noise=False)
    m = load_manifest(folder)
    entry = m.trials[0]
    log = read_log(entry.log)
    t_c, _ = first_contact(log, after=0.02)
    return log, t_c, setup_for(entry.name, log, t_c, m, entry)


def test_an_estimator_started_in_flight_reports_the_state_it_started_on():
    # the first sample must not be filtered twice (a prediction a sample ahead of a fix of
    # now): at 2.4 m/s it moved the first estimate by 1 cm and 4 cm/s
    state = {
        "position": (0.6, 0.0, -2.0),
        "velocity": (2.4, 0.0, 0.0),
        "quaternion": (1.0, 0.0, 0.0, 0.0),
        "rates": (0.0, 0.0, 0.0),
        "altitude": 2.0,
    }
    sc = SitlScenario(
        kind="state",
        vehicle="navi",
        description="start",
        wall=Wall.thesis(1.5),
        state=state,
        hold_attitude=(0.0, 0.0, 0.0),
    )
    for error in (None, (np.array([0.001, 0.0, 0.0]), np.array([-0.03, 0.01, 0.0]))):
        messages: list = []
        fly(sc, 0.05, noise=False, estimate=True, estimate_error=error, messages=messages)
        log = from_messages("start", messages)
        p, v = np.array(state["position"]), np.array(state["velocity"])
        if error is not None:
            p, v = p + error[0], v + error[1]
        assert log.pos_t[0] == 0.0
        assert log.position[0] == pytest.approx(p, abs=1e-6)
        assert log.velocity[0] == pytest.approx(v, abs=1e-6)


def test_an_imu_latency_reaches_the_attitude_loop_of_a_resimulation(clean_setup):
    # the nominal model and the candidates fly on the estimate too: a delayed IMU delays the
    # attitude loop's feedback, and the attitude after the impact differs (flown on the true
    # state, the logged attitude would be the same to round-off)
    log, t_c, setup = clean_setup
    setup = dataclasses.replace(setup, companion=False)  # the autopilot alone
    nominal = resimulate(setup)
    delayed = resimulate(setup, [("imu-latency", {"latency": 25.0})])
    t = log.imu_t[(log.imu_t > t_c) & (log.imu_t < t_c + 0.3)]
    roll_pitch = np.abs(nominal.signals(t)[:, 6:8] - delayed.signals(t)[:, 6:8])
    assert np.nanmax(roll_pitch) > math.radians(0.3)


def test_a_noise_free_log_is_reproduced_from_its_start_on_the_estimate(clean_setup):
    # the same model, set-up and onboard code from the logged state, both on the estimate from
    # exact sensors: the logged start's float32 round-off only, which a hard contact (this
    # one peaks at 88 m/s²) amplifies to 0.1 % of its peak in the IMU and 0.2 mm/s
    log, t_c, setup = clean_setup
    sim = resimulate(setup)
    t = log.imu_t[log.imu_t < t_c + 0.7]
    real, simulated = log.signals(t), sim.signals(t)
    diff = np.abs(real - simulated)
    assert np.nanmax(diff[:, 0:6]) < 1e-3 * np.nanmax(np.abs(real[:, 0:3]))
    assert np.nanmax(diff[:, 6:12]) < 1e-4 and np.nanmax(diff[:, 12:]) < 5e-4
    before = t < t_c  # before the contact, round-off alone
    assert np.nanmax(diff[before, 0:6]) < 1e-3 and np.nanmax(diff[before, 6:]) < 1e-5
    assert first_contact(sim, after=0.02)[0] == pytest.approx(t_c, abs=1e-6)


def test_replicas_start_on_the_logged_estimate_from_a_truth_within_its_accuracy(clean_setup):
    setup = clean_setup[2]
    seed = replica_seeds(0, 0, 1)[0]
    rep = resimulate(setup, (), seed)
    # the replica's estimator starts where the log's estimate was; its truth is off that by
    # the draw, which the noise replicas' spread then carries
    assert rep.position[0] == pytest.approx(setup.position, abs=1e-6)
    assert rep.velocity[0] == pytest.approx(setup.velocity, abs=1e-6)
    # the draws have the filter's settled covariance, p and v correlated, per axis
    est = Estimator(load_estimator_params(), 9.80665, DT)
    cov = est._steady_covariance()
    draws = np.array([np.stack(start_error(s)) for s in range(3000)])  # (n, 2, 3)
    pv = draws.transpose(0, 2, 1).reshape(-1, 2)
    assert np.cov(pv.T) == pytest.approx(cov, rel=0.08)
    assert np.std(pv[:, 1]) == pytest.approx(math.sqrt(cov[1, 1]), rel=0.05)


def test_every_replica_of_every_trial_has_its_own_seed():
    seeds = [replica_seeds(3, i, 6) for i in range(10)]
    flat = [s for row in seeds for s in row]
    assert len(set(flat)) == 60  # the trials' evidence is independent from trial to trial
    assert min(flat) > 10_000  # never a small integer a log's own noise may come from
    assert replica_seeds(3, 4, 6) == seeds[4]  # reproducible from the recorded seed
    assert replica_seeds(4, 4, 6) != seeds[4]
