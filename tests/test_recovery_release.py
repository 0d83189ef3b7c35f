"""The pinned-case manoeuvre (crp_onboard/release.py) against the thesis's two-stage law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crp_onboard.params import load_params
from crp_onboard.release import ARREST, RELEASE, into_wall_rate, state
from sitl.rotations import quat_from_euler
from sitl.studies.montecarlo import Trial, run_full_trial

E_N = np.array([-1.0, 0.0, 0.0])  # the thesis wall's normal, out of the wall (NED)


def test_pinned_state_from_attitude_and_rates():
    """Thrust 60° into the wall: pinned; still turning into it: arrest; not: release."""
    q = quat_from_euler(0.0, math.radians(-60.0), 0.0)  # nose up: thrust tilted toward +X
    pa = math.radians(40.0)
    assert state(q, np.zeros(3), E_N, pa, 1.0) == RELEASE
    turning_in = np.array([0.0, -3.0, 0.0])  # pitching further nose up
    assert into_wall_rate(q, turning_in, E_N) > 1.0
    assert state(q, turning_in, E_N, pa, 1.0) == ARREST
    level = quat_from_euler(0.0, math.radians(-20.0), 0.0)
    assert state(level, turning_in, E_N, pa, 1.0) is None  # not pinned: the normal law
    assert state(q, np.zeros(3), np.full(3, np.nan), pa, 1.0) is None  # no ê_N yet


@pytest.mark.parametrize("law, frees", [("thesis", False), ("release", True)])
def test_release_frees_a_35_degree_collision_the_thesis_law_does_not(law, frees):
    """ζ = 35° at 1.5 m/s, head on: the thesis law leaves the vehicle flat on the wall until
    the 3 s limit; letting go frees it and it is upright and off the wall within it."""
    p = load_params()
    p.reorientation.law = law
    row = run_full_trial(Trial(0, 0.0, -35.0, 0.0, 1.5, "full"), params=p)
    assert row["collided"] and row["zeta_deg"] == pytest.approx(35.0, abs=0.5)
    assert row["success"] is frees
    if frees:
        assert row["recovery_time"] < 3.0 and row["drift_away_from_wall"] > 0.0


def _run_after_spike(params, gyro_after, spike_samples=4, n=30):
    """A 3 g wall spike along +X (no characterization: stage 2 from detection), then a level
    vehicle with body rates ``gyro_after``; returns the phase after each sample."""
    from crp_onboard.frames import G
    from crp_onboard.messages import Sample
    from crp_onboard.pipeline import Pipeline

    params.characterization.enabled = False
    pipe = Pipeline(params)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    hover = np.array([0.0, 0.0, -G])
    phases = []
    for k in range(n):
        spike = 5 <= k < 5 + spike_samples
        accel = np.array([-3.0 * G, 0.0, -G]) if spike else hover
        gyro = np.zeros(3) if k < 5 + spike_samples else np.asarray(gyro_after, float)
        phases.append(pipe.step(Sample(k * 5000, accel, gyro, level)).status.phase)
    return phases


def test_completion_needs_off_the_wall_upright_and_steady_but_not_yaw_still():
    """Recovered: upright, roll/pitch rates below rate_tolerance and the spike over; a yaw spin
    of 3 rad/s does not hold it back, a roll rate of 1.5 rad/s and a lasting spike do."""
    from crp_onboard.messages import Phase

    p = load_params()
    assert p.reorientation.rate_tolerance == pytest.approx(1.0)
    yaw = _run_after_spike(load_params(), (0.0, 0.0, 3.0))
    k_done = yaw.index(Phase.RECOVERED)
    assert k_done == 9  # the first sample after the 4-sample spike (5..8): still upright
    roll = _run_after_spike(load_params(), (1.5, 0.0, 0.0))
    assert Phase.RECOVERED not in roll
    long_spike = _run_after_spike(load_params(), (0.0, 0.0, 0.0), spike_samples=20)
    assert long_spike.index(Phase.RECOVERED) == 25  # not while the wall still pushes
