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
