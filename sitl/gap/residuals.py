"""Real minus simulated, aligned at first contact: per signal, per 25 ms bin and per window,
in units of the noise that the simulation itself says the comparison has.

Alignment: τ = t − t_C on each side, t_C from each log's own accelerometer spike
(``sitl.gap.events.first_contact``). The noise of a bin mean has two parts, and the larger
is taken: the mean square, over re-simulations with sensor noise (replicas with different noise
seeds, which carry IMU noise through the onboard code's closed loop), of the replica's bin mean
minus the noise-free simulation's (the residual a noisy flight of the simulated vehicle itself
would show, including where noise changes a discrete decision such as the sample a collision is
detected at), and the log's own measurement noise (from sample-to-sample differences before
contact) over the bin.
A floor per unit keeps noise-free signals (motion capture in a simulated log) from weighing in
beyond what matters.

The gap of a trial is ``mean(z²) − E₀`` over its bins and signals, z the bin mean residual
over its noise (floor included) and E₀ what the median noise replica gives: about 0 when the
residual is noise alone, > 0 when it is systematic. A set of trials'
gap is reported as ``sqrt(max(median gap, 0))``: the systematic RMS residual in noise units of
the typical trial. The median, because one trial can diverge from every simulation for a
reason no model change fixes (a flight whose detector fired on a noise spike, say): it should
not decide the verdict for the others.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from sitl.gap.flightlog import SIGNALS, TrialLog

BIN = 0.025  # s
# The windows, τ in s from first contact; "first contact" and "recovery" are per trial
WINDOWS = ("approach", "first contact", "0-50 ms", "50-150 ms", "150-500 ms", "recovery")
# the smallest residual that matters, per unit (1 σ floor of a bin mean)
FLOOR = {"m/s²": 0.05, "rad/s": 0.005, "rad": 0.002, "m": 0.002, "m/s": 0.01}
_FLOOR = np.array([FLOOR[u] for u in SIGNALS.values()])
POOL_BINS = 2  # replica variance pooled over ±2 neighbouring bins (more degrees of freedom)


@dataclass
class Aligned:
    """One trial's real signals on its own IMU samples, τ relative to first contact."""

    tau: np.ndarray  # (N,) s
    real: np.ndarray  # (N, 15)
    bins: np.ndarray  # (N,) bin index of each sample
    n_bins: int
    t_c: float  # s, real first contact
    measurement_var: np.ndarray  # (15,) per-sample measurement noise variance of the real log

    @property
    def bin_start(self) -> np.ndarray:
        """(n_bins,) τ at which each bin starts, s."""
        return (math.floor(self.tau[0] / BIN) + np.arange(self.n_bins)) * BIN


def align(real: TrialLog, t_c: float, t0: float, t_end: float) -> Aligned:
    sel = (real.imu_t >= t0 - 1e-9) & (real.imu_t <= t_end + 1e-9)
    t = real.imu_t[sel]
    tau = t - t_c
    sig = real.signals(t)
    start = math.floor(tau[0] / BIN)
    bins = np.floor(tau / BIN).astype(int) - start
    pre = real.imu_t < t_c - 0.02
    before = real.signals(real.imu_t[pre]) if pre.sum() > 5 else sig
    # white-noise variance from first differences: var(x_k − x_{k−1}) = 2σ²
    var = np.nanvar(np.diff(before, axis=0), axis=0) / 2.0
    return Aligned(
        tau=tau, real=sig, bins=bins, n_bins=int(bins.max()) + 1, t_c=t_c, measurement_var=var
    )


def sim_on(al: Aligned, sim: TrialLog, t_c_sim: float) -> np.ndarray:
    """The simulated signals at the real samples' τ, aligned on the simulation's own t_C (the
    real one if the simulation has no spike)."""
    t_c = t_c_sim if math.isfinite(t_c_sim) else al.t_c
    return sim.signals(t_c + al.tau)


def bin_means(al: Aligned, x: np.ndarray) -> np.ndarray:
    """(n_bins, 15) means of x (N, 15) per bin (NaN where a bin has no finite sample)."""
    out = np.full((al.n_bins, x.shape[1]), np.nan)
    for b in range(al.n_bins):
        sel = al.bins == b
        if sel.any():
            out[b] = _nanmean(x[sel])  # a signal with no finite sample in the bin stays NaN
    return out


def _nanmean(x, axis: int = 0) -> np.ndarray:
    """``np.nanmean`` without its warning on an all-NaN slice: a bin or window that no replica
    reaches stays NaN, and the callers' ``fmax`` takes the measurement noise there instead."""
    with warnings.catch_warnings(action="ignore", category=RuntimeWarning):
        return np.nanmean(x, axis=axis)


def _noise_from(al: Aligned, means: np.ndarray) -> np.ndarray:
    """(n_bins, 15) variance of a bin-mean residual from replica bin means (K, bins, 15)."""
    counts = np.bincount(al.bins, minlength=al.n_bins).astype(float)
    meas = al.measurement_var[None, :] / np.maximum(counts[:, None], 1.0)
    if len(means):
        rep = _nanmean(means**2)
        pooled = np.array(
            [_nanmean(rep[max(0, b - POOL_BINS) : b + POOL_BINS + 1]) for b in range(al.n_bins)]
        )
    else:
        pooled = np.zeros_like(meas)
    return np.fmax(pooled, meas) + _FLOOR[None, :] ** 2


def bin_noise(al: Aligned, deviations: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """(noise, expected): the (n_bins, 15) variance of a bin-mean residual (see module
    docstring), and E₀, the mean z² over bins and signals that the median replica gives
    against it (``replica_z2``): what noise alone gives. The median, because noise changes the
    closed loop's discrete decisions now and then, and a replica that diverged must not set the
    level for a flight that did not. ``deviations``: each replica's signals minus the
    noise-free simulation's, (N, 15) each."""
    means = np.array([bin_means(al, r) for r in deviations]) if deviations else np.zeros((0,))
    if len(means) < 2:
        noise = _noise_from(al, means)
    else:
        # a log is divided by the noise of every leave-one-out replica set in turn, and its z²
        # averaged (the harmonic mean of those variances): it then stands to the noise
        # estimate exactly as each replica does in ``replica_z2``, so noise alone gives it the
        # replicas' level, E₀, in expectation
        inverse = [1.0 / _noise_from(al, np.delete(means, k, axis=0)) for k in range(len(means))]
        noise = 1.0 / np.mean(inverse, axis=0)
    levels = [float(np.nanmean(z2)) for z2 in replica_z2(al, deviations)]
    return noise, float(np.median(levels)) if levels else 1.0


def replica_z2(al: Aligned, deviations: list[np.ndarray]) -> list[np.ndarray]:
    """Each replica's (n_bins, 15) z² against the noise the *other* replicas give.

    Leave-one-out, so that a replica stands to the noise estimate as a real log does: a
    replica's own deviation inside the variance it is divided by pulls its z² down (over K
    replicas pooled over 2·POOL_BINS + 1 bins, its mean z² is 1 in expectation, an independent
    flight's ν/(ν − 2) with ν the pooled degrees of freedom), which makes noise alone look like a
    gap of a few tenths of σ. With fewer than two replicas, against all of them."""
    if not deviations:
        return []
    means = np.array([bin_means(al, r) for r in deviations])
    if len(means) < 2:
        return [means[0] ** 2 / _noise_from(al, means)]
    return [means[k] ** 2 / _noise_from(al, np.delete(means, k, axis=0)) for k in range(len(means))]


# The signals by sensor: an effect seen by one sensor alone (an accelerometer lever arm) is
# diluted in the mean over all 15 signals, whose spread the trajectory-level (strongly
# correlated) position and velocity residuals dominate; per group it stands out.
GROUPS: dict[str, tuple[int, ...]] = {
    "accelerometer": (0, 1, 2),
    "gyroscope": (3, 4, 5),
    "attitude": (6, 7, 8),
    "position": (9, 10, 11),
    "velocity": (12, 13, 14),
}


def replica_levels(z2: list[np.ndarray], columns=slice(None)) -> list[float]:
    """Each noise replica's mean z² over the bins and ``columns`` (``replica_z2``: its gap
    before E₀)."""
    return [float(np.nanmean(z[:, columns])) for z in z2]


def null_spread(levels: list[float]) -> float:
    """Standard deviation of the replicas' own levels (``replica_levels``): how far a trial's
    gap strays from 0 through noise alone. Infinite with fewer than two replicas."""
    return float(np.std(levels, ddof=1)) if len(levels) > 1 else math.inf


def predictive_z(level: float, levels: list[float]) -> float:
    """A log's mean z² (``level``) against its K noise replicas' (``levels``), as a standard
    normal deviate: the prediction statistic t = (level − mean) / (s √(1 + 1/K)) is Student's t
    with K − 1 degrees of freedom when the log is one more noisy flight of the model (the
    replicas' levels roughly normal), and is mapped through that distribution onto N(0, 1), so
    that six replicas' uncertain spread does not give noise alone heavy tails. 0 with fewer
    than two replicas or a non-finite level."""
    k = len(levels)
    if k < 2 or not math.isfinite(level):
        return 0.0
    m, s = float(np.mean(levels)), float(np.std(levels, ddof=1))
    return t_as_normal((level - m) / max(s * math.sqrt(1.0 + 1.0 / k), 1e-12), k - 1)


def t_as_normal(t: float, dof: int) -> float:
    """Student's t with ``dof`` degrees of freedom mapped onto the standard normal deviate of
    the same tail probability (each tail on its own side), capped at ±Z_CAP."""
    from scipy import stats

    if t > 0:
        z = float(stats.norm.isf(stats.t.sf(t, dof)))
    else:
        z = float(stats.norm.ppf(stats.t.cdf(t, dof)))
    return float(np.clip(z, -Z_CAP, Z_CAP))


Z_CAP = 30.0  # beyond this a deviate is "certainly not noise" (and the tails underflow)


def noise_z2(sim_binned: np.ndarray, real_binned: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The squared residuals in noise units, (log − simulation)² / bin-mean noise variance, per
    bin and signal (``bin_noise``): the gaps' and the per-sensor evidence's. The fits' signed
    residuals are their square roots' (``diagnose._scored``); each is kept in its own rounding,
    as the fits' paths follow the last bit (a CM fit ended 85 % instead of 91 % on a rewrite)."""
    return (real_binned - sim_binned) ** 2 / noise


def trial_gap(
    sim_binned: np.ndarray, real_binned: np.ndarray, noise: np.ndarray, expected: float
) -> float:
    """mean(z²) − E₀ over the trial's bins and signals (``bin_noise``)."""
    return float(np.nanmean(noise_z2(sim_binned, real_binned, noise))) - expected


def systematic(gaps) -> float:
    """A set of trial gaps as the systematic RMS residual in noise units (median trial)."""
    g = np.asarray(list(gaps), dtype=float)
    g = g[~np.isnan(g)]
    return math.sqrt(max(float(np.median(g)), 0.0)) if len(g) else math.nan


def window_masks(
    al: Aligned, first_contact_duration: float, recovery: tuple[float, float] | None
) -> dict[str, np.ndarray]:
    """Sample masks of the windows, τ in s (recovery: detection to recovered, from the real
    CRP_STATUS; without one, 0.5 s to the end)."""
    tau = al.tau
    dur = first_contact_duration if math.isfinite(first_contact_duration) else 0.05
    rec = recovery if recovery is not None else (0.5, tau[-1])
    return {
        "approach": tau < 0.0,
        "first contact": (tau >= 0.0) & (tau <= dur),
        "0-50 ms": (tau >= 0.0) & (tau < 0.05),
        "50-150 ms": (tau >= 0.05) & (tau < 0.15),
        "150-500 ms": (tau >= 0.15) & (tau < 0.5),
        "recovery": (tau >= rec[0]) & (tau <= rec[1]),
    }


def window_noise(al: Aligned, mask: np.ndarray, deviations: list[np.ndarray]) -> np.ndarray:
    """(15,) variance of a window-mean residual: replica deviations or measurement noise,
    floored."""
    n = max(int(mask.sum()), 1)
    meas = al.measurement_var / n
    if deviations and mask.any():
        rep = _nanmean([_nanmean(r[mask]) ** 2 for r in deviations])
    else:
        rep = np.zeros_like(meas)
    return np.fmax(rep, meas) + _FLOOR**2


def sample_band(deviations: list[np.ndarray], al: Aligned) -> np.ndarray:
    """(N, 15) 1-σ band of a single-sample residual: RMS replica deviation (smoothed over ±2
    samples) or measurement noise, for the report's plots."""
    meas = np.broadcast_to(al.measurement_var, al.real.shape)
    if deviations:
        var = _nanmean(np.array(deviations) ** 2)
        kernel = np.ones(5) / 5.0
        var = np.array([np.convolve(var[:, i], kernel, mode="same") for i in range(var.shape[1])]).T
    else:
        var = np.zeros_like(meas)
    return np.sqrt(np.fmax(var, meas))


# ----- steady offsets: the approach window as one bin -------------------------------------------
# A constant offset (an accelerometer bias) is small against the noise of every 25 ms bin, but it
# is the same over the whole approach, whose mean has a far smaller noise. Before first contact
# (τ < 0; t_C is where the spike's rising edge crossed half of 1 g, so no sample of the contact
# itself is in it) the flight is steady and the window is ~0.24 s long (the manifest's
# before_contact).


def approach_mask(al: Aligned) -> np.ndarray:
    """The samples before first contact, τ < 0."""
    return al.tau < 0.0


def approach_view(al: Aligned) -> Aligned:
    """The approach samples of ``al`` as one bin: with it (and the nominal signals and replica
    deviations restricted to ``approach_mask``) ``bin_means``, ``bin_noise``, ``replica_z2``
    and ``trial_gap`` give the gap of the approach-window means (one value per signal) against
    the noise replicas' own approach means, leave-one-out as for the bins."""
    m = approach_mask(al)
    return Aligned(
        tau=al.tau[m],
        real=al.real[m],
        bins=np.zeros(int(m.sum()), dtype=int),
        n_bins=1,
        t_c=al.t_c,
        measurement_var=al.measurement_var,
    )


def steady_z(al: Aligned, nominal: np.ndarray, deviations: list[np.ndarray]) -> np.ndarray:
    """(15,) each signal's approach-window mean residual (real − noise-free simulation) as a
    signed standard normal deviate against the trial's noise replicas' approach means: the
    prediction t of ``predictive_z`` (the log is one more draw beside the K replicas, so against
    all of them it is Student's t with K − 1 degrees of freedom, as a replica is against the
    other K − 1), mapped onto N(0, 1). The replicas' spread is floored (in quadrature, as
    ``_noise_from`` does), so that a signal noise leaves untouched (motion capture in a
    simulated log) does not read a rounding error as an offset: at FLOOR over the square root
    of the approach's bins, what the bin gap's floors, one per bin, make of a window mean (an
    offset there counts as in the bins' mean z², neither less nor more). 0 where a signal has
    no finite approach sample or fewer than two replicas have one."""
    m = approach_mask(al)
    if not m.any():
        return np.zeros(al.real.shape[1])
    floor = _FLOOR / math.sqrt(len(np.unique(al.bins[m])))
    r = _nanmean(al.real[m] - nominal[m])
    reps = np.array([_nanmean(d[m]) for d in deviations]) if deviations else np.zeros((0, len(r)))
    out = np.zeros(len(r))
    for i in range(len(r)):
        x = reps[:, i][np.isfinite(reps[:, i])] if len(reps) else np.zeros(0)
        if len(x) < 2 or not math.isfinite(r[i]):
            continue
        s = math.sqrt(float(np.var(x, ddof=1)) + floor[i] ** 2)
        k = len(x)
        out[i] = t_as_normal((r[i] - float(np.mean(x))) / (s * math.sqrt(1.0 + 1.0 / k)), k - 1)
    return out
