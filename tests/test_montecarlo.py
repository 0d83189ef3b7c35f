"""The Monte Carlo campaigns: draws, determinism, local workers against a Dask cluster."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.studies.montecarlo import TABLE_5_2, draw_trials, run_campaign, summarize


def same(rows_a: list[dict], rows_b: list[dict]) -> bool:
    """Equal rows, NaN equal to NaN (a NaN that crossed a process boundary is another object,
    and NaN != NaN)."""

    def key(v):
        return "nan" if isinstance(v, float) and math.isnan(v) else v

    return [{k: key(v) for k, v in r.items()} for r in rows_a] == [
        {k: key(v) for k, v in r.items()} for r in rows_b
    ]


def test_draws_follow_table_5_2_and_the_seed():
    trials = draw_trials(500, seed=11, kind="phase")
    for key, (lo, hi) in TABLE_5_2.items():
        v = np.array([getattr(t, f"{key}_deg" if key != "speed" else "speed") for t in trials])
        assert lo <= v.min() and v.max() <= hi
        assert v.max() - v.min() > 0.9 * (hi - lo)  # uniform over the whole range
    assert draw_trials(500, 11, "phase") == trials  # same seed, same campaign
    assert draw_trials(500, 12, "phase") != trials
    assert [t.noise_seed for t in trials[:3]] == [12, 13, 14]  # recorded, one per trial
    with pytest.raises(ValueError, match="campaign kind 'phse': allowed phase, full"):
        draw_trials(5, 1, "phse")
    with pytest.raises(ValueError, match="--trials 0: allowed 1 to 1000000"):
        draw_trials(0, 1, "phase")


def test_phase_campaign_rows_and_summary():
    rows = run_campaign(draw_trials(6, seed=4, kind="phase"), jobs=2, progress=False)
    assert [r["index"] for r in rows] == list(range(6))  # trial order, whatever the workers
    hit = [r for r in rows if r["collided"]]
    assert hit
    for r in hit:
        assert 0.0 <= r["detection_delay_ms"] < 50.0  # within Δt_R,MAX of §5.1
        assert -1.0 <= r["cri"] <= 1.0 and r["category"] in ("AB", "AS", "L", "TS", "TB")
    s = summarize(rows)
    assert s["collided"] + s["not_colliding"] == 6
    assert math.isfinite(s["median_detection_delay_ms"])


def test_full_campaign_is_the_same_on_one_worker_and_on_two():
    trials = draw_trials(4, seed=9, kind="full")
    one = run_campaign(trials, jobs=1, progress=False)
    two = run_campaign(trials, jobs=2, progress=False)
    assert same(one, two)
    assert all(r["collided"] for r in one)
    assert {"success", "recovery_time", "horizontal_drift", "height_loss"} <= set(one[0])


def test_a_local_dask_cluster_gives_the_local_results():
    distributed = pytest.importorskip("distributed", reason="dask[distributed] is in the extra")
    trials = draw_trials(4, seed=5, kind="full")
    local = run_campaign(trials, jobs=2, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:  # fmt: skip
        dask = run_campaign(trials, scheduler=cluster.scheduler_address, progress=False)
    assert same(dask, local)


def test_trial_warm_up_is_the_starting_state_with_its_own_noise_draws():
    """The campaign's warm-up (WARMUP s before the 5 cm start): samples of the steady starting
    state, one IMU-noise draw each, so the detector meets the start with its estimates settled."""
    from sitl.scenario import CollisionScenario
    from sitl.sensors.imu import Imu
    from sitl.studies.montecarlo import SAMPLE_DT, WARMUP, _vehicle
    from sitl.trial import run_trial

    v = _vehicle("navi")
    sc = CollisionScenario.from_euler(5.0, -20.0, 10.0, 1.0, duration=0.02, gap=0.05,
                                      approach=True)  # fmt: skip
    n = round(WARMUP / SAMPLE_DT)
    quiet = run_trial(v, sc, record_dt=0.005, imu=Imu(v.imu, seed=3, noise=False), imu_warmup=n)
    noisy = run_trial(v, sc, record_dt=0.005, imu=Imu(v.imu, seed=3, noise=True), imu_warmup=n)
    w0, w = quiet.imu["warmup_accel"], noisy.imu["warmup_accel"]
    assert w0.shape == w.shape == (n, 3)
    assert np.allclose(w0, quiet.imu["accel"][0])  # the start state, as the record's first sample
    sigma = np.sqrt(np.diag(v.imu.accel_covariance))
    assert np.all(np.abs(w.mean(axis=0) - w0[0]) < 4.0 * sigma / math.sqrt(n))
    assert np.allclose(w.std(axis=0), sigma, rtol=0.15)  # independent draws, not one repeated
