"""The pinned-case manoeuvre (crp_onboard/release.py) against the thesis's two-stage law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crp_onboard.frames import G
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


@pytest.mark.parametrize(
    "law, away, frees", [("thesis", 0.0, False), ("release", 0.0, True), ("release", 0.12, True)]
)
def test_release_frees_a_35_degree_collision_the_thesis_law_does_not(law, away, frees):
    """ζ = 35° at 1.5 m/s, head on: the thesis law leaves the vehicle flat on the wall until
    the 3 s limit; letting go frees it and it is upright and off the wall within it; with
    away_distance 0.12 m (the IMU's lower bound) it ends at least 0.10 m off the wall."""
    p = load_params()
    p.reorientation.law = law
    p.reorientation.away_distance = away
    row = run_full_trial(Trial(0, 0.0, -35.0, 0.0, 1.5, "full"), params=p)
    assert row["collided"] and row["zeta_deg"] == pytest.approx(35.0, abs=0.5)
    assert row["success"] is frees
    if frees:
        assert row["recovery_time"] < 3.0 and row["drift_away_from_wall"] > 0.0
    if frees and away:
        assert row["drift_away_from_wall"] >= 0.10


def _run_after_spike(params, gyro_after, spike_samples=4, n=30, away_tilt=0.0):
    """A 3 g wall spike along +X (no characterization: stage 2 from detection), then a level
    vehicle with body rates ``gyro_after`` (or, with ``away_tilt``, one pitched that much nose
    down, flying off along −X at g tan(away_tilt)); returns the phase after each sample."""
    from crp_onboard.messages import Sample
    from crp_onboard.pipeline import Pipeline

    params.characterization.enabled = False
    pipe = Pipeline(params)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    hover = np.array([0.0, 0.0, -G])
    phases = []
    for k in range(n):
        spike = 5 <= k < 5 + spike_samples
        q = level
        accel = np.array([-3.0 * G, 0.0, -G]) if spike else hover
        if away_tilt and k >= 5 + spike_samples:
            q = quat_from_euler(0.0, away_tilt, 0.0)
            accel = np.array([0.0, 0.0, -G / math.cos(away_tilt)])
        gyro = np.zeros(3) if k < 5 + spike_samples else np.asarray(gyro_after, float)
        phases.append(pipe.step(Sample(k * 5000, accel, gyro, q)).status.phase)
    return phases


def test_completion_needs_off_the_wall_upright_and_steady_but_not_yaw_still():
    """Recovered: upright, roll/pitch rates below rate_tolerance and the spike over; a yaw spin
    of 3 rad/s does not hold it back, a roll rate of 1.5 rad/s and a lasting spike do."""
    from crp_onboard.messages import Phase

    p = load_params()
    assert p.reorientation.rate_tolerance == pytest.approx(1.0)
    yaw = _run_after_spike(_no_away(), (0.0, 0.0, 3.0))
    k_done = yaw.index(Phase.RECOVERED)
    assert k_done == 9  # the first sample after the 4-sample spike (5..8): still upright
    roll = _run_after_spike(_no_away(), (1.5, 0.0, 0.0))
    assert Phase.RECOVERED not in roll
    long_spike = _run_after_spike(_no_away(), (0.0, 0.0, 0.0), spike_samples=20)
    assert long_spike.index(Phase.RECOVERED) == 25  # not while the wall still pushes


def _with_away(distance: float = 0.12):
    p = load_params()
    p.reorientation.away_distance = distance
    return p


def _no_away():
    p = load_params()
    p.reorientation.away_distance = 0.0
    return p


def test_completion_needs_the_vehicle_off_the_wall_by_away_distance():
    """After the spike, a vehicle hovering level where it touched is never recovered; one
    flying off along ê_N at g tan(0.25 rad) is, once ½ a t² passes away_distance (with
    away_rebound 0, the strict lower bound; the default also counts half the velocity the spike
    gave after its peak, and so recovers sooner)."""
    from crp_onboard.messages import Phase

    p = _with_away()
    strict = _with_away()
    strict.reorientation.away_rebound = 0.0
    stays = _run_after_spike(strict, (0.0, 0.0, 0.0), n=200)
    assert Phase.RECOVERED not in stays
    tilt = p.reorientation.away_tilt
    leaves = _run_after_spike(strict, (0.0, 0.0, 0.0), n=200, away_tilt=tilt)
    k_done = leaves.index(Phase.RECOVERED)
    t_needed = math.sqrt(2.0 * 0.12 / (G * math.tan(tilt)))  # s of free flight from rest
    k_free = 9 + 2  # the first sample after the spike (5..8), and the 3-sample contact mean
    assert k_done == pytest.approx(k_free + t_needed / 0.005, abs=1.5)
    sooner = _run_after_spike(_with_away(), (0.0, 0.0, 0.0), n=200, away_tilt=tilt)
    assert sooner.index(Phase.RECOVERED) < k_done - 10


def test_away_from_wall_is_zero_in_contact_and_restarts_at_a_new_contact():
    from crp_onboard.away import AwayFromWall
    from crp_onboard.messages import Sample

    away = AwayFromWall((0.019, 0.0081, -0.048), contact_g=0.5, rebound=0.0)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    tilt = 0.25
    q_away = quat_from_euler(0.0, tilt, 0.0)  # nose down: thrust toward −X (= ê_N)
    thrust = np.array([0.0, 0.0, -G / math.cos(tilt)])
    away.reset(Sample(0, np.array([-3.0 * G, 0.0, -G]), np.zeros(3), level), E_N)
    xs = []
    for k in range(1, 120):
        wall = k < 4 or 80 <= k < 83  # the first contact, and a second one at k = 80
        accel = np.array([-3.0 * G, 0.0, -G]) if wall else thrust
        xs.append(away.update(Sample(k * 5000, accel, np.zeros(3), level if wall else q_away)))
    assert xs[:5] == [0.0] * 5  # in contact, and the 3-sample mean still says so
    t = (79 - 6) * 0.005  # free from sample 6 to 79
    assert xs[78] == pytest.approx(0.5 * G * math.tan(tilt) * t * t, rel=0.05)
    assert xs[80] == 0.0 and xs[81] == 0.0  # back at the wall: from its surface again
    assert 0.0 < xs[-1] < xs[78]


def test_away_tilt_waits_until_the_vehicle_has_been_upright_and_steady():
    """With away_distance on, the setpoint is plain upright while the vehicle is still righting
    itself (tilted 0.5 rad, rolling at 2 rad/s), and tilts away_tilt toward ê_N from the first
    sample it is upright and steady, until the distance is reached (docs/recovery.md §7)."""
    from crp_onboard.frames import rotate
    from crp_onboard.messages import Sample
    from crp_onboard.pipeline import Pipeline

    p = _with_away()
    p.characterization.enabled = False
    p.reorientation.away_rebound = 0.0
    pipe = Pipeline(p)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    tilted = quat_from_euler(0.5, 0.0, 0.0)
    hover = np.array([0.0, 0.0, -G])

    def thrust_tilt_toward_wall_normal(sp) -> float:
        """The setpoint's tilt (rad) toward the pipeline's ê_N; 0 for any tilt across it."""
        axis = rotate(sp.q, (0.0, 0.0, -1.0))  # the setpoint's thrust axis, NED
        e_n = pipe.reorientation.e_n
        tilt = math.acos(max(-1.0, min(1.0, -float(axis[2]))))
        return tilt if float(axis @ e_n) > 0.999 * math.sin(tilt) else -tilt

    tilts = []
    for k in range(40):
        if 5 <= k < 9:  # the wall spike along +X
            s = Sample(k * 5000, np.array([-3.0 * G, 0.0, -G]), np.zeros(3), level)
        elif k < 20:  # still righting: tilted and rolling
            s = Sample(k * 5000, hover, np.array([2.0, 0.0, 0.0]), tilted)
        else:  # upright and steady, hovering where it touched
            s = Sample(k * 5000, hover, np.zeros(3), level)
        out = pipe.step(s)
        if out.setpoint is not None and out.setpoint.recovery:
            tilts.append((k, thrust_tilt_toward_wall_normal(out.setpoint)))
    righting = [a for k, a in tilts if k < 20]
    after = [a for k, a in tilts if k >= 20]
    assert righting and max(abs(a) for a in righting) < 1e-6  # upright target only
    assert after and after[0] == pytest.approx(p.reorientation.away_tilt, abs=1e-6)
    assert all(a == pytest.approx(p.reorientation.away_tilt, abs=1e-6) for a in after)


def test_away_study_truth_ends_the_recovery_at_the_true_distance():
    """sitl.studies.away_study's oracle: a mild collision (ζ 5°, 1 m/s) is upright and off the
    wall 2 mm from where it touched 61 ms after contact; told the simulator's displacement
    along the wall normal, the away stage holds completion back until the campaign's own
    measure reaches away_distance (and no longer than the tilt toward ê_N needs)."""
    from sitl.studies.away_study import Task, run_task

    trial = Trial(0, 0.0, -5.0, 0.0, 1.0, "full")
    off = run_task(Task(trial, 0.0, 0.25, 0.0, True))
    on = run_task(Task(trial, 0.10, 0.25, 0.0, True))
    assert off["success"] and on["success"]
    assert off["drift_away_from_wall"] < 0.01
    assert 0.10 <= on["drift_away_from_wall"] < 0.12
    assert on["recovery_time"] > off["recovery_time"] + 0.05


def test_thesis_law_frees_the_35_degree_collision_on_px4s_default_airmode():
    """The thesis pipeline's reading (docs/recovery.md §8): on PX4's default MC_AIRMODE = 0 the
    allocation only ever lowers the collective, so the thesis law no longer presses the pinned
    vehicle harder while its attitude loop saturates, and the ζ = 35° collision it leaves on
    the wall with airmode (above) is freed and upright within the 3 s."""
    t = Trial(0, 0.0, -35.0, 0.0, 1.5, "full", law="thesis", detector="thesis", airmode=0)
    row = run_full_trial(t)
    assert row["collided"] and row["success"]
    assert 0.5 < row["recovery_time"] < 3.0  # slow: gravity rights it off the wall


def test_airmode_outside_0_and_1_is_refused():
    from sitl.studies.montecarlo import draw_trials

    with pytest.raises(ValueError, match="airmode 2: allowed 0 or 1"):
        draw_trials(3, 1, "full", airmode=2)
