"""The diagnosis's null calibration: a log of noise alone stands to the model's noise replicas
as one more replica does (``residuals.bin_noise``, ``replica_z2``, ``predictive_z``), and a gap
within noise names a candidate only on held-out evidence beyond the library's own chances
(``fit.verdict``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from sitl.gap import fit, residuals
from sitl.sensors.imu import ImuSample
from sitl.unmodelled.sensing import ImuLowPass

N, BINS = 270, 54  # 1.35 s at 200 Hz, 25 ms bins


def _aligned() -> residuals.Aligned:
    bins = np.repeat(np.arange(BINS), 5)
    return residuals.Aligned(tau=np.arange(N) * 0.005, real=None, bins=bins, n_bins=BINS,
                             t_c=0.0, measurement_var=np.zeros(15))  # fmt: skip


def _flight(rng) -> np.ndarray:
    """Residual of one noisy flight: white IMU and attitude noise, and position and velocity
    errors that wander (strongly correlated along a flight, as the estimate's are)."""
    x = 0.2 * rng.standard_normal((N, 15))
    x[:, 9:] = 0.003 * np.cumsum(rng.standard_normal((N, 6)), axis=0)
    return x


def test_noise_alone_stands_to_its_replicas_as_a_replica_does():
    """40 noise-only trials, 6 replicas each: their z against their replicas average 0 and
    spread about 1, and the trials together are within noise. Dividing a replica by a noise
    estimate its own deviation is part of (the in-sample way) pulls its level down, and then
    noise alone looks systematic: that is asserted too, as the reason for leaving it out."""
    rng = np.random.default_rng(5)
    al = _aligned()
    z, z_in_sample = [], []
    for _ in range(40):
        devs = [_flight(rng) for _ in range(6)]
        real = _flight(rng)
        noise, _ = residuals.bin_noise(al, devs)
        level = float(np.nanmean(residuals.bin_means(al, real) ** 2 / noise))
        z.append(residuals.predictive_z(level, residuals.replica_levels(
            residuals.replica_z2(al, devs))))  # fmt: skip
        means = np.array([residuals.bin_means(al, r) for r in devs])
        whole = residuals._noise_from(al, means)
        inside = [float(np.nanmean(m**2 / whole)) for m in means]
        data = float(np.nanmean(residuals.bin_means(al, real) ** 2 / whole))
        z_in_sample.append((data - np.median(inside)) / np.std(inside, ddof=1))
    z = np.array(z)
    assert abs(z.mean()) < 0.3 and 0.7 < z.std() < 1.3
    combined = np.clip(z[:10], -3, 3).sum() / math.sqrt(10)
    assert combined < fit.NULL_Z
    assert np.mean(z_in_sample) > 0.8  # the bias leaving one out removes


def test_predictive_z_is_students_t_mapped_onto_the_normal():
    levels = [1.0, 1.1, 0.9, 1.05, 0.95, 1.0]
    m, s = np.mean(levels), np.std(levels, ddof=1)
    assert residuals.predictive_z(m, levels) == pytest.approx(0.0, abs=1e-12)
    t95 = stats.t.ppf(0.95, 5)  # the one-sided 5 % of a prediction from 6 replicas
    assert residuals.predictive_z(m + t95 * s * math.sqrt(1 + 1 / 6), levels) == pytest.approx(
        1.6449, abs=1e-3
    )
    assert residuals.predictive_z(m - 1e6, levels) < -5  # the lower tail too
    assert residuals.predictive_z(math.nan, levels) == 0.0 and residuals.predictive_z(2.0, [1]) == 0


def _ranked(shrink: float, p: float) -> dict:
    return {"effect": "accel-bias", "subsystem": "sensing and estimation", "shrink": shrink,
            "p": p, "improved_trials": 10, "n": 10,
            "confidence": "high" if shrink >= 0.5 and p <= 0.05 else "none"}  # fmt: skip


def test_within_noise_a_candidate_is_named_only_beyond_the_librarys_chances():
    """A gap below the noise gate by its size: named only when the best candidate removes
    most of it from held-out trials with p ≤ 0.05 shared by all candidates tried."""
    ranking = [_ranked(0.85, 0.001)] + [_ranked(0.1, 0.5)] * 19  # 20 candidates: p ≤ 0.0025
    effect, status, why = fit.verdict(0.16, ranking, ["accel-bias"], 0.5)
    assert (effect, status) == ("accel-bias", "named") and "0.0025" in why
    ranking[0] = _ranked(0.85, 0.004)  # enough for one candidate, not for twenty
    assert fit.verdict(0.16, ranking, [], 0.5)[:2] == (None, "no effect needed")
    ranking[0] = _ranked(0.3, 0.001)  # consistent but removes too little
    assert fit.verdict(0.16, ranking, [], 0.5)[:2] == (None, "no effect needed")
    assert fit.verdict(0.16, [], [], 0.5)[:2] == (None, "no effect needed")


def test_too_few_trials_are_said_to_be_too_few():
    """The one-sided Wilcoxon p on n held-out trials is at least 2⁻ⁿ (scipy's exact test, all
    improved): on 3 trials an effect cannot be named at p ≤ 0.05 however well it fits, and the
    verdict says how many trials naming needs instead of only "not enough"."""
    for n in range(1, 9):
        assert fit.wilcoxon_greater(np.arange(1.0, n + 1)) == pytest.approx(fit.p_floor(n))
    assert [fit.trials_for(p) for p in (0.05, 0.0025, 0.5)] == [5, 9, 1]
    few = {**_ranked(0.9, 0.125), "n": 3, "improved_trials": 3, "confidence": "low"}
    effect, status, why = fit.verdict(2.0, [few], [], 9.0)
    assert (effect, status) == (None, "low confidence") and "fly at least 5 trials" in why
    enough = {**few, "n": 10, "p": 0.2}
    assert "fly at least" not in fit.verdict(2.0, [enough], [], 9.0)[2]
    # within noise on 8 trials with 20 candidates: 2⁻⁸ = 0.0039 > 0.05 / 20
    quiet = [{**_ranked(0.9, 0.0039), "n": 8}] + [_ranked(0.1, 0.5)] * 19
    effect, status, why = fit.verdict(0.16, quiet, [], 0.5)
    assert (effect, status) == (None, "no effect needed") and "fly at least 9 trials" in why


def test_imu_low_pass_delays_and_smooths():
    """First order, exact for a held step: 1 − exp(−t/τ) at the samples; white noise comes
    out with variance a/(2 − a) of its own (a = 1 − exp(−step/τ)), which no delay does."""
    lp = ImuLowPass(0.01)
    out = [lp.imu(None, ImuSample(0.0, np.zeros(3), np.zeros(3)), None)]
    for k in range(1, 6):
        out.append(lp.imu(None, ImuSample(k * 0.005, np.ones(3), np.full(3, 2.0)), None))
    t = np.arange(1, 6) * 0.005
    assert [o.accel[0] for o in out[1:]] == pytest.approx(1 - np.exp(-t / 0.01), abs=1e-12)
    assert [o.gyro[2] for o in out[1:]] == pytest.approx(2 * (1 - np.exp(-t / 0.01)), abs=1e-12)
    rng = np.random.default_rng(2)
    lp = ImuLowPass(0.01)
    y = np.array([lp.imu(None, ImuSample(0.0, x, x), None).accel
                  for x in rng.standard_normal((20000, 3))])  # fmt: skip
    a = 1 - math.exp(-0.5)
    assert y[100:].var() == pytest.approx(a / (2 - a), rel=0.05)
    with pytest.raises(ValueError, match="within"):
        ImuLowPass(0.5)


def test_a_second_effect_one_sensor_sees_is_found_under_the_first(monkeypatch):
    """A pair: a drag-like effect in every signal and an accelerometer offset. After the first
    is chosen, all signals together are within noise but the accelerometer's remainder stands
    out: the per-sensor rule on the remainder fits the offset on top (``_sensor_remainder``).
    Without the offset no sensor stands out and nothing is added. The "simulations" here are
    signal arrays: each chosen effect adds its pattern."""
    from sitl.gap import diagnose as dg
    from sitl.vehicle import load_vehicle

    monkeypatch.setattr(dg, "_aligned", lambda t, sim: (sim, 0.0))
    rng = np.random.default_rng(4)
    al = _aligned()
    pattern = np.sin(np.linspace(0, 6, N))[:, None] * np.ones(15) * 40.0  # the drag's signature

    def signals(chosen) -> np.ndarray:
        x = np.zeros((N, 15))
        for name, v in chosen:
            if name == "rotor-drag":
                x += v["coefficient"] * pattern
            elif name == "accel-bias":
                x[:, :3] += [v["x"], v["y"], v["z"]]
        return x

    class Runner:
        def run(self, tasks, desc):
            return [signals(chosen) for _, chosen, _ in tasks]

    def trials(offset):
        out = []
        for i in range(8):
            devs = [_flight(rng) for _ in range(6)]
            real = signals([("rotor-drag", {"coefficient": 0.05})]) + _flight(rng)
            real[:, :2] += offset
            noise, expected = residuals.bin_noise(al, devs)
            t = dg.Trial(f"t{i}", None, None, 0.0, 0.0, None, i, al,
                         residuals.bin_means(al, real), {}, None, noise, expected)  # fmt: skip
            t.deviations = devs
            t.null_z2 = residuals.replica_z2(al, devs)
            t.null_levels = residuals.replica_levels(t.null_z2)
            out.append(t)
        return out

    navi = load_vehicle("navi")
    chosen = [("rotor-drag", {"coefficient": 0.05})]
    names = ["rotor-drag", "accel-bias", "gyro-bias"]
    found = dg._sensor_remainder(Runner(), trials(0.08), navi, chosen, names)
    assert found is not None and found["signals"] == "accelerometer"
    assert found["group_z"]["accelerometer"] >= dg.GROUP_Z
    step = found["step"]
    assert step["accepted"] and step["effects"] == ["rotor-drag", "accel-bias"]
    assert step["gain_over_previous"] >= fit.ADD_SHRINK and step["p"] <= fit.NAME_P
    assert dg._sensor_remainder(Runner(), trials(0.0), navi, chosen, names) is None


def _fit(name: str, after: np.ndarray) -> fit.Fit:
    """A candidate of two grid points: nominal (gap 4 in every trial) and one fitted point."""
    gaps = np.vstack([np.full(len(after), 4.0), after])
    return fit.leave_one_out(name, [{"x": 0.0}, {"x": 1.0}], gaps, 0)


def test_two_families_the_held_out_trials_cannot_tell_apart_name_neither():
    """A centre-of-mass shift and a rotor thrust spread both trim the attitude loop: when both
    explain the gap and the leader is not better trial by trial, nothing is named."""
    rng = np.random.default_rng(8)
    leader = _fit("rotor-spread", 0.5 + 0.2 * rng.standard_normal(10))
    close = _fit("mass-properties", leader.after + 0.1 * rng.standard_normal(10))
    worse = _fit("wall-effect", leader.after + 0.5 + 0.05 * rng.random(10))
    weak = _fit("gyro-bias", np.full(10, 3.5))  # explains little: no rival
    for f in (leader, close, worse):
        assert fit.confidence(f) == "high"
    ranking = [leader, close, worse, weak]
    found = fit.rivals(ranking, ["rotor-spread"])
    assert [r["effect"] for r in found] == ["mass-properties"]
    assert fit.rivals(ranking, ["rotor-spread", "mass-properties"]) == []  # a pair, not rivals
    ranked = [_ranked(f.shrink, f.p) | {"effect": f.effect} for f in ranking]
    effect, status, why = fit.verdict(2.0, ranked, ["rotor-spread"], 9.0, found)
    assert (effect, status) == (None, "low confidence") and "mass-properties" in why
    assert fit.verdict(2.0, ranked, ["rotor-spread"], 9.0, [])[:2] == ("rotor-spread", "named")


def test_trials_no_point_matches_do_not_choose_the_point():
    # the CM shift's per-trial gaps (noise units²) as measured on the independent benchmark:
    # the true CM matches six trials within noise, while four contacts diverge with the sensor
    # noise whatever the CM (the true CM's own noisy re-simulations: gaps 30 to 3,300); a CM
    # 13 mm off in cm_z (a fit with the relative loss) shares the misfit among all ten. The fits'
    # loss chooses the true CM; the sum of relative gaps chose the point off it
    nominal = [298.4, 838.2, 857.1, 430.9, 7768.6, 522.1, 3252.9, 1089.1, 4950.3, 6083.7]
    true_cm = [-0.3, 2.8, 2.8, -0.3, 139.8, 1.4, 669.6, 0.6, 2705.5, 117.5]
    shared = [5.1, 28.1, 11.5, 109.8, 240.5, 11.5, 600.8, 18.1, 121.4, 49.2]
    gaps = np.array([nominal, true_cm, shared])
    f = fit.leave_one_out("mass-properties", [{"p": 0.0}, {"p": 1.0}, {"p": 2.0}], gaps, 0)
    assert f.best == 1
    assert (f.fold_choice == 1).all()
    relative = (gaps / np.maximum(gaps[0], 1.0)).sum(axis=1)
    assert relative[2] < relative[1]  # what the relative sum would have chosen
    # and held out, the true CM is what the median trial says is better
    assert residuals.systematic(gaps[1]) < residuals.systematic(gaps[2])
