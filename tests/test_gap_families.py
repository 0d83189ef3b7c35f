"""crp gap's candidate families and honest fits: fractional latencies, the thrust-loss family's
time constants, mass properties through ``Effect.plant`` and the snapshot's angular
acceleration, sensor scale and bias, rotor k_t spread, the star design, the continuous
bounded fit (widened, on a bound, every value simulated) and per-trial evidence."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from sitl.effects import Effect, Snapshot
from sitl.gap import fit
from sitl.gap.candidates import LIBRARY, Context, apply
from sitl.gap.diagnose import _per_trial_evidence
from sitl.sensors.imu import Imu, ImuSample
from sitl.simulator import Simulator, Wall
from sitl.unmodelled.delay import FractionalDelay
from sitl.unmodelled.mass import MassProperties
from sitl.unmodelled.propulsion import (
    ActuatorLatency,
    ContactThrustLoss,
    PerRotorMotorLag,
    RotorThrustSpread,
)
from sitl.unmodelled.sensing import ImuLatency, SensorError
from sitl.vehicle import load_vehicle


def snap(t=0.0, touching=(), **kw) -> Snapshot:
    contact = np.zeros((4, 1), bool)
    for j in touching:
        contact[j, 0] = True
    base = dict(
        t=t,
        position=np.zeros(3),
        velocity=np.zeros(3),
        quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
        body_rates=np.zeros(3),
        rotor_speeds=np.full(4, 500.0),
        in_contact=contact,
        first_contact_time=math.nan,
    )
    return Snapshot(**{**base, **kw})


# ----- what is reported is what is simulated --------------------------------------------------
def test_a_latency_between_samples_is_simulated_as_given():
    line = FractionalDelay(1.5)
    out = [float(line([k])[0]) for k in range(6)]
    assert out == pytest.approx([0.0, 0.0, 0.5, 1.5, 2.5, 3.5])  # a ramp, 1.5 samples late
    imu = ImuLatency(0.0075)  # 7.5 ms at 200 Hz: 1.5 samples, not rounded to 2
    reads = [
        imu.imu(snap(), ImuSample(k * 0.005, np.full(3, k), np.zeros(3)), None) for k in range(6)
    ]
    assert [r.accel[0] for r in reads][2:] == pytest.approx([0.5, 1.5, 2.5, 3.5])
    act = ActuatorLatency(0.0125)  # 2.5 samples
    s = snap(rotor_speeds=np.full(4, 400.0))
    cmds = [act.motor_command(s, np.full(4, 400.0 + 10 * k))[0] for k in range(6)]
    assert cmds[3:] == pytest.approx([405.0, 415.0, 425.0])


# ----- the families' physics ---------------------------------------------------------------------
def test_thrust_loss_sets_in_and_recovers_with_its_time_constants():
    eff = ContactThrustLoss(0.6, onset=0.01, recovery=0.05, others=0.25)
    assert eff.thrust_gain(snap(0.0)) is None  # nothing touched yet
    gains = [eff.thrust_gain(snap(0.005 * k, touching=(0,))) for k in range(1, 41)]
    g = gains[-1]
    assert g[0] == pytest.approx(0.4, abs=1e-3)  # the touching rotor: 1 − fraction
    assert g[1:] == pytest.approx([0.85] * 3, abs=1e-3)  # the others: 1 − others · fraction
    # after one onset time constant, 1 − e⁻¹ of the loss (sampled every 5 ms from t = 5 ms)
    assert 1.0 - gains[1][0] == pytest.approx(0.6 * (1 - math.exp(-1.0)), rel=1e-6)
    t_release = 0.2
    released = [eff.thrust_gain(snap(t_release + 0.005 * k)) for k in range(1, 11)]
    lost = 1.0 - released[-1][0]  # 50 ms after release: e⁻¹ of the loss left
    assert lost == pytest.approx(0.6 * math.exp(-1.0), rel=1e-3)
    gentle = ContactThrustLoss(0.5, min_speed=2.0)  # only intense first contacts lose thrust
    assert gentle.thrust_gain(snap(0.005, touching=(0,), velocity=np.array([1.5, 0, 0]))) is None
    hard = ContactThrustLoss(0.5, min_speed=2.0)
    assert hard.thrust_gain(snap(0.005, touching=(0,), velocity=np.array([2.4, 0, 0])))[0] == 0.5
    instant = ContactThrustLoss(0.4)
    assert instant.thrust_gain(snap(0.005, touching=(2,))) == pytest.approx([1, 1, 0.6, 1])
    assert instant.thrust_gain(snap(0.010)) is None


def test_rotor_spread_keeps_the_total_thrust():
    eff = RotorThrustSpread(roll=0.05, pitch=-0.02, diagonal=0.01)
    g = eff.thrust_gain(snap())
    assert g.sum() == pytest.approx(4.0)
    assert g[0] + g[1] - g[2] - g[3] == pytest.approx(4 * 0.05)  # starboard stronger
    # with the common part, any four rotors: one 9 % weak rotor (port rear) exactly
    weak = RotorThrustSpread(roll=0.0225, pitch=0.0225, diagonal=-0.0225, common=-0.0225)
    assert weak.thrust_gain(snap()) == pytest.approx([1.0, 1.0, 0.91, 1.0])


def test_each_motor_follows_its_own_time_constant():
    # any four time constants are a mean and three spreads (rotors SF, SR, PR, PF)
    eff = PerRotorMotorLag(0.045, roll=-0.005, pitch=0.0, diagonal=-0.010)
    assert eff.taus == pytest.approx([0.03, 0.05, 0.04, 0.06])
    s = snap(rotor_speeds=np.full(4, 400.0))
    out = [eff.motor_command(s, np.full(4, 500.0)) for _ in range(8)]  # a step at 200 Hz
    t = 0.005 * np.arange(1, 9)
    expected = 400.0 + 100.0 * (1.0 - np.exp(-t[:, None] / eff.taus[None, :]))
    assert np.array(out) == pytest.approx(expected, rel=1e-9)  # the exact first-order step
    model = SimpleNamespace(_replace=lambda **kw: kw)
    assert eff.plant(model) == {"motor_tau": 0.0}  # the physics flies ideal motors under it
    navi = load_vehicle("navi")
    fam = LIBRARY["motor-dynamics"]
    nominal = {p.name: p.nominal_value(navi) for p in fam.parameters}
    same = apply(Context(navi, ()), [("motor-dynamics", {**nominal, "time_constant": 0.04})])
    assert same.vehicle.motor_tau == 0.04 and same.effects == []  # no spread: the kernel's lag
    spread = {**nominal, "time_constant": 0.045, "tau_roll": -5.0, "tau_diagonal": -10.0}
    lags = [e for e in apply(Context(navi, ()), [("motor-dynamics", spread)]).effects
            if isinstance(e, PerRotorMotorLag)]  # fmt: skip
    assert len(lags) == 1 and lags[0].taus == pytest.approx([0.03, 0.05, 0.04, 0.06])


def test_sensor_scale_and_bias_per_axis():
    eff = SensorError(gyro_scale=(0.1, 0.0, -0.05), accel_bias=(0.0, 0.3, 0.0))
    out = eff.imu(snap(), ImuSample(0.0, np.array([1.0, 2.0, -9.8]), np.ones(3)), None)
    assert out.gyro == pytest.approx([1.1, 1.0, 0.95])
    assert out.accel == pytest.approx([1.0, 2.3, -9.8])


def test_a_shifted_centre_of_mass_pitches_the_vehicle_and_moves_the_imu_lever_arm():
    navi = load_vehicle("navi")
    d = np.array([0.02, 0.0, 0.0])  # the true CM 20 mm forward of the file's
    sim = Simulator(navi, walls=[Wall.thesis(10.0)], effects=[MassProperties(d)])
    sim.reset(position=(0.0, 0.0, -2.0))
    snap_ = sim.snapshot()
    i_yy = sim.model.inertia[1, 1]  # about the true CM (parallel axis included)
    assert i_yy == pytest.approx(navi.inertia[1, 1] + navi.mass * 0.02**2)
    nominal = Simulator(navi, walls=[Wall.thesis(10.0)])
    nominal.reset(position=(0.0, 0.0, -2.0))
    moment0 = navi.inertia @ nominal.snapshot().angular_acceleration  # the file's own trim
    thrust = 4 * navi.k_t * navi.hover_speed**2
    # thrust through the file's CM, now 20 mm behind the true one: nose down by d_x T
    expected = sim.model.inertia_inv @ (moment0 + np.array([0.0, -0.02 * thrust, 0.0]))
    assert snap_.angular_acceleration == pytest.approx(expected, rel=1e-6, abs=1e-9)
    assert snap_.angular_acceleration[1] < -10.0  # rad/s²: the vehicle pitches, visibly
    # the IMU reads the specific force at its true place, r_S − d from the true CM
    imu = Imu(navi.imu, noise=False)
    reading = imu.sample(sim).accel
    moved = type(navi.imu)(**{**navi.imu.__dict__, "position": navi.imu.position - d})
    plain = Simulator(navi, walls=[Wall.thesis(10.0)])
    plain.model = sim.model  # the same plant, without the effect's IMU correction
    plain.reset(position=(0.0, 0.0, -2.0))
    assert reading == pytest.approx(Imu(moved, noise=False).true_specific_force(plain), abs=1e-9)


def test_star_design_and_missing_values_are_nominal():
    navi = load_vehicle("navi")
    loss = LIBRARY["contact-thrust-loss"]
    grid = loss.grid(navi)
    assert loss.nominal(navi) in grid
    # every point varies at most one parameter away from the centre (fraction 0.5)
    centre = {"fraction": 0.5, "onset": 0.0, "recovery": 0.0, "others": 0.0, "min_speed": 0.0}
    for pt in grid:
        if pt != loss.nominal(navi):
            assert sum(pt[k] != centre[k] for k in pt) <= 1
    assert len(grid) < 20  # not the 7·3·4·3 of a product
    # a parameter not given takes its nominal value
    change = apply(Context(navi, (Wall.thesis(),)), [("contact-thrust-loss", {"fraction": 0.5})])
    (eff,) = change.effects
    assert (eff.fraction, eff.onset, eff.recovery, eff.others, eff.min_speed) == (0.5, 0, 0, 0, 0)
    for name in ("mass-properties", "gyro-scale", "accel-bias", "rotor-spread", "imu-position"):
        assert name in LIBRARY and all(p.bounds for p in LIBRARY[name].parameters)


# ----- the continuous fit ---------------------------------------------------------------------
def _quadratic_fit(optimum: float, limits=(0.0, 10.0)):
    """A 1-parameter 'candidate' whose per-trial gap is (x − optimum)² + 1, grid 0..2."""
    grid = [{"x": x} for x in (0.0, 1.0, 2.0)]
    n = 4
    gap = lambda x: np.full(n, (x - optimum) ** 2 + 1.0)  # noqa: E731
    calls = []

    def evaluate(values):
        calls.append(values["x"])
        # each trial's gap is its residual's square, less E₀ = −1
        return gap(values["x"]), [np.array([values["x"] - optimum])] * n

    f = fit.leave_one_out("q", grid, np.array([gap(p["x"]) for p in grid]), nominal=0)
    union, search = fit.optimize(f, evaluate, {"x": limits}, budget=20)
    return union, search, calls


def test_a_star_family_also_tries_its_axes_optima_combined():
    # one weak rotor is a roll, a pitch, a diagonal and a common change at once: near no point
    # of the star, which tries each alone; the axes' parabola vertices, combined, are that point
    from sitl.gap.diagnose import _star_combination

    navi = load_vehicle("navi")
    fam = LIBRARY["rotor-spread"]
    grid = fam.grid(navi)
    truth = {"roll": 2.25, "pitch": 2.25, "diagonal": -2.25, "common": -2.25}
    loss = [1.0 + sum((g[k] - truth[k]) ** 2 for k in truth) for g in grid]
    gaps = np.array([[x] * 5 for x in loss])
    point = _star_combination(fam, navi, grid, gaps, grid.index(fam.nominal(navi)))
    assert point == pytest.approx(truth)
    flat = np.ones((len(grid), 5))  # nothing to gain along any axis: the centre, no new point
    assert _star_combination(fam, navi, grid, flat, 0) is None


def test_a_fit_beyond_the_grid_widens_the_search_and_lands_inside_the_bounds():
    union, search, calls = _quadratic_fit(3.3)
    assert search.widened == ["x"] and search.box["x"][1] > 2.0
    assert union.best_values["x"] == pytest.approx(3.3, abs=0.1)
    assert fit.at_bound(union.best_values["x"], (0.0, 10.0), 0.0) is None
    # every reported value, all trials' and each fold's, is a point that was simulated
    simulated = {0.0, 1.0, 2.0, *calls}
    assert union.best_values["x"] in simulated
    assert all(v["x"] in simulated for v in union.fold_values)


def test_a_fit_wanting_more_than_the_bound_says_so():
    union, _, _ = _quadratic_fit(25.0, limits=(0.0, 10.0))
    assert union.best_values["x"] == pytest.approx(10.0, abs=0.1)
    assert fit.at_bound(union.best_values["x"], (0.0, 10.0), 0.0) == "upper"
    assert fit.at_bound(0.0, (0.0, 10.0), 0.0) is None  # the nominal end is "no change"


def test_a_five_parameter_family_is_fitted_in_a_few_jacobians():
    """The mass-properties case: five parameters, each trial's residuals moving in their own
    direction with each (mildly non-linear). From a star grid the least-squares fit reaches the
    true point within the budget the diagnosis gives five parameters."""
    from sitl.gap.diagnose import _budget

    rng = np.random.default_rng(5)
    names = ["a", "b", "c", "d", "e"]
    truth = np.array([0.6, -0.4, 0.3, 0.8, -0.7])
    jac = [rng.standard_normal((30, 5)) for _ in range(6)]
    calls = []

    def z_of(x):
        d = np.asarray(x) - truth
        return [j @ d + 0.1 * (j @ d) ** 2 for j in jac]

    def evaluate(values):
        calls.append(values)
        z = z_of([values[k] for k in names])
        return np.array([float(np.mean(zi**2)) for zi in z]), z

    grid = [dict.fromkeys(names, 0.0)]
    grid += [{**dict.fromkeys(names, 0.0), k: x} for k in names for x in (-1.0, 1.0)]
    gaps = np.array([evaluate(p)[0] for p in grid])
    calls.clear()
    f = fit.leave_one_out("mass", grid, gaps, nominal=0)
    union, search = fit.optimize(f, evaluate, dict.fromkeys(names, (-2.0, 2.0)), _budget(5))
    found = np.array([union.best_values[k] for k in names])
    assert np.abs(found - truth).max() < 0.02
    # the start is a grid point: evaluated again (a cache hit in the diagnosis), not counted
    assert search.evaluations == len(calls) - 1 <= _budget(5) and not search.widened


# ----- per-trial evidence -----------------------------------------------------------------------
def test_an_effect_in_a_few_trials_is_fitted_on_them():
    levels = [0.99, 1.0, 1.01, 0.985, 1.015, 1.0]  # the replicas' own mean z², spread 0.01
    trials = [SimpleNamespace(name=f"t{i}", null_levels=levels, expected=1.0) for i in range(10)]
    gaps = np.zeros(10)
    gaps[[2, 5, 7]] = [0.8, 1.2, 0.5]  # three trials far outside their noise replicas
    ev = _per_trial_evidence(trials, gaps, fit_baseline := 0.0)
    assert ev["subset"] and ev["fitted_on"] == [2, 5, 7] and fit_baseline == 0.0
    gaps[[5, 7]] = 0.0
    ev = _per_trial_evidence(trials, gaps, 0.0)
    assert not ev["subset"] and ev["standing_out"] == ["t2"] and len(ev["fitted_on"]) == 10


def test_an_effect_one_sensor_sees_stands_out_in_that_sensors_signals(monkeypatch):
    """A lever arm lives in the accelerometer's three signals: per sensor it stands out there
    alone, and the gap over those signals is five times the gap over all fifteen (in real
    flights the correlated position and velocity residuals also widen the all-signal spread);
    noise alone stands out in no sensor (``diagnose._group_evidence``, ``_restrict``)."""
    from sitl.gap import diagnose as dg
    from sitl.gap import residuals

    monkeypatch.setattr(dg, "_aligned", lambda t, sim: (sim, 0.0))  # sims are signal arrays
    rng = np.random.default_rng(11)
    n, bins = 200, np.repeat(np.arange(40), 5)

    def trials(offset):
        out = []
        for _ in range(8):
            al = residuals.Aligned(tau=np.arange(n) * 0.005, real=None, bins=bins, n_bins=40,
                                   t_c=0.0, measurement_var=np.zeros(15))  # fmt: skip
            devs = [rng.standard_normal((n, 15)) for _ in range(6)]  # replicas − nominal
            real = rng.standard_normal((n, 15))
            real[:, :3] += offset  # the accelerometer reads off
            noise, expected = residuals.bin_noise(al, devs)
            t = dg.Trial("t", None, None, 0.0, 0.0, None, None, al,
                         residuals.bin_means(al, real), {}, None, noise, expected)  # fmt: skip
            t.deviations = devs
            out.append(t)
        return out

    nominal = [np.zeros((n, 15))] * 8
    quiet = dg._group_evidence(trials(0.0), nominal)
    assert max(quiet.values()) < dg.GROUP_Z
    seen = trials(0.4)
    groups = dg._group_evidence(seen, nominal)
    assert groups["accelerometer"] >= dg.GROUP_Z
    assert max(v for k, v in groups.items() if k != "accelerometer") < dg.GROUP_Z
    whole = [dg._gap(t, s) for t, s in zip(seen, nominal, strict=True)]
    dg._restrict(seen, residuals.GROUPS["accelerometer"])
    alone = [dg._gap(t, s) for t, s in zip(seen, nominal, strict=True)]
    assert seen[0].columns == [0, 1, 2]
    assert np.median(alone) > 3 * np.median(whole) > 0  # five times less diluted


# ----- the contact law per contact ------------------------------------------------------------
class _Law(Effect):
    """An effect changing the contact law of some bumpers (k, n, μ_C factors)."""

    def __init__(self, law):
        self.law = np.asarray(law, dtype=float)

    def contact_law(self, snap):
        return self.law


def _collide(vehicle, effects=()):
    sim = Simulator(vehicle, walls=[Wall.thesis(1.5)], effects=list(effects))
    sim.reset(position=(1.5 - 0.2, 0.0, -2.0), velocity_ned=(2.0, 0.0, 0.0))
    for _ in range(40):
        sim.step(0.005, np.full(4, vehicle.hover_speed))
    return sim


def test_a_per_contact_law_is_the_same_physics_as_the_vehicle_parameter():
    from dataclasses import replace

    navi = load_vehicle("navi")
    # every contact with k × 2, n × 0.8, μ_C × 0: the vehicle with those parameters, exactly
    law = _Law([2.0, 0.8, 0.0])
    changed = replace(navi, k_contact=2 * navi.k_contact, n_contact=0.8 * navi.n_contact)
    a, b = _collide(navi, [law]), _collide(changed.with_friction(0.0))
    assert a.contacts and a.y == pytest.approx(b.y, rel=1e-9, abs=1e-12)
    # one bumper only: its contacts change, the thesis's law elsewhere
    only0 = np.ones((4, 1, 3))
    only0[0, 0, 0] = 4.0
    c, d = _collide(navi, [_Law(only0)]), _collide(navi)
    first = {x.bumper for x in d.contacts}
    assert 0 in first  # bumper 0 touches in this collision
    peak = lambda s: max(x.peak_normal_force for x in s.contacts if x.bumper == 0)  # noqa: E731
    assert peak(c) > 1.2 * peak(d)
