"""crp gap's steady-offset rule: an offset the same over the approach stands out in the
approach-window mean (``residuals.steady_z``, combined by ``diagnose._steady_evidence``) where
noise alone does not, and the approach as one bin (``diagnose._approach_only``) then gives the
offset trial a gap against its noise replicas that a noise trial does not have, while the whole
flight's bins, kept in the view, tell a bias from an IMU tilt."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from sitl.gap import residuals
from sitl.gap.diagnose import REPLICAS, STEADY_Z, _gap_on, _steady_evidence, _steady_view
from sitl.gap.flightlog import SIGNAL_NAMES

N_SIG = len(SIGNAL_NAMES)
RATE = 200.0  # Hz, samples
# per-sample white noise per signal: 0.3 m/s² accel, 0.02 rad/s gyro, 5 mrad attitude,
# 2 mm position, 1 cm/s velocity
SIGMA = np.array([0.3] * 3 + [0.02] * 3 + [0.005] * 3 + [0.002] * 3 + [0.01] * 3)


def _flight(rng, offset: np.ndarray, after_contact: bool = False):
    """One trial: 0.24 s of approach and 0.3 s after contact, a noise-free nominal (a smooth
    manoeuvre), the real log = nominal + per-sample noise + a slowly varying closed-loop
    wander (what makes replicas' approach means differ by more than white noise), and
    ``offset`` throughout (after first contact only with ``after_contact``); REPLICAS noise
    replicas drawn the same way without it."""
    tau = np.arange(-0.24, 0.30, 1.0 / RATE)
    nominal = np.outer(np.sin(8.0 * tau), SIGMA * 5.0)

    def noisy():
        wander = np.outer(np.ones_like(tau), rng.normal(0.0, SIGMA / 6.0))
        return nominal + wander + rng.normal(0.0, SIGMA, (len(tau), N_SIG))

    where = (tau >= 0.0) if after_contact else np.ones_like(tau, dtype=bool)
    real = noisy() + np.outer(where, offset)
    start = int(np.floor(tau[0] / residuals.BIN))
    bins = np.floor(tau / residuals.BIN).astype(int) - start
    al = residuals.Aligned(
        tau=tau,
        real=real,
        bins=bins,
        n_bins=int(bins.max()) + 1,
        t_c=1.0,
        measurement_var=SIGMA**2,
    )
    deviations = [noisy() - nominal for _ in range(REPLICAS)]
    return SimpleNamespace(al=al, nominal=nominal, deviations=deviations)


OFFSET = np.zeros(N_SIG)
OFFSET[0], OFFSET[1] = 0.35, -0.25  # the benchmark's accelerometer offset, m/s²


def _trials(seed: int, offset: np.ndarray, n: int = 10, after_contact: bool = False):
    rng = np.random.default_rng(seed)
    return [_flight(rng, offset, after_contact) for _ in range(n)]


def test_a_constant_accelerometer_offset_stands_out_in_the_approach_mean():
    z = _steady_evidence(_trials(1, OFFSET))
    assert z["accel x"] >= STEADY_Z
    assert z["accel y"] <= -STEADY_Z
    others = [abs(v) for k, v in z.items() if k not in ("accel x", "accel y")]
    assert max(others) < STEADY_Z


def test_noise_alone_stays_below_the_steady_threshold():
    for seed in (2, 3, 4):
        z = _steady_evidence(_trials(seed, np.zeros(N_SIG)))
        assert max(abs(v) for v in z.values()) < STEADY_Z, (seed, z)


def test_a_residual_after_first_contact_does_not_reach_the_approach_mean():
    z = _steady_evidence(_trials(1, 10.0 * OFFSET, after_contact=True))
    assert max(abs(v) for v in z.values()) < STEADY_Z


def test_a_trial_at_zero_noise_spread_is_floored_not_infinite():
    # a noise-free signal (motion capture in a simulated log): replicas identical to the
    # nominal; a residual far below the floor is not an offset
    t = _flight(np.random.default_rng(5), np.zeros(N_SIG))
    t.deviations = [np.zeros_like(d) for d in t.deviations]
    t.al.real = t.nominal + 1e-6
    assert np.all(np.abs(residuals.steady_z(t.al, t.nominal, t.deviations)) < 0.1)


def _prepared(t):
    """The trial as ``diagnose`` leaves it before the rules: binned real signals, bin noise,
    E₀ and the replicas' z² on the whole flight."""
    t.real_binned = residuals.bin_means(t.al, t.al.real)
    t.noise, t.expected = residuals.bin_noise(t.al, t.deviations)
    t.null_z2 = residuals.replica_z2(t.al, t.deviations)
    t.columns, t.whole = slice(None), None
    return t


def _steady_gap(t, sim: np.ndarray) -> float:
    """``diagnose._gap`` in the steady view of a simulation ``sim`` at the whole flight's
    samples."""
    approach = residuals.approach_mask(t.whole[0])
    return _gap_on(t, sim[approach], sim)


COLS = residuals.GROUPS["accelerometer"]


def test_the_approach_as_one_bin_gives_the_offset_a_gap_and_noise_none():
    offset = _prepared(_trials(6, OFFSET, n=1)[0])
    quiet = [_prepared(t) for t in _trials(7, np.zeros(N_SIG), n=8)]
    for t in (offset, *quiet):
        n_approach = int(residuals.approach_mask(t.al).sum())
        nominal = t.nominal
        _steady_view(t, COLS)
        assert t.al.n_bins == 1 and len(t.al.tau) == n_approach == len(t.nominal)
        assert t.real_binned.shape == (1, N_SIG) and t.noise.shape == (1, N_SIG)
        t.whole_nominal = nominal
    assert _steady_gap(offset, offset.whole_nominal) > 5.0  # many σ of the window mean
    gaps = [_steady_gap(t, t.whole_nominal) for t in quiet]
    # noise trials: about 0 (E₀ removed), within a few of their replicas' spread
    assert abs(float(np.median(gaps))) < 1.0
    for t, g in zip(quiet, gaps, strict=True):
        assert abs(g) < 4.0 * max(t.null_spread, 0.5)


def test_the_steady_view_keeps_the_whole_flight_so_a_tilt_loses_to_a_bias():
    # an IMU tilt reads gravity as the same approach offset as a bias, but it also turns the
    # contact spike: the whole flight's bins tell them apart
    t = _prepared(_trials(8, OFFSET, n=1)[0])
    nominal = t.nominal.copy()
    _steady_view(t, COLS)
    bias = nominal + OFFSET[None, :]
    tilt = bias.copy()
    contact = (t.whole[0].tau >= 0.0) & (t.whole[0].tau < 0.05)
    tilt[contact, 1] += 3.0  # 2° of a 90 m/s² spike onto y
    assert _steady_gap(t, bias) < 1.0 < _steady_gap(t, tilt) - _steady_gap(t, bias)
    assert _steady_gap(t, nominal) > 5.0
