"""The noise model checked: the logs' IMU noise against the vehicle file's.

Every gap of ``crp gap`` is measured in units of the noise that re-simulations with the vehicle
file's sensor noise give (``residuals.bin_noise``). A real IMU noisier than the file makes every
trial look like a gap; a quieter one hides effects. So before any effect is ranked, the noise
is measured where the flight is quiet: the approach, from ``SETTLE`` after the re-simulation's
start to ``MARGIN`` before first contact, where the vehicle holds an attitude at a steady speed
and what changes from one 200 Hz sample to the next is the sensor's noise.

The statistic is the sample-to-sample difference d = x[k+1] − x[k] of each axis: a smooth
signal (a steady tilt, a slow drift, a bias, an effect's steady offset) cancels in it to first
order, white noise of σ gives E[d²] = 2σ². Per sensor (accelerometer, gyroscope) the logs' S =
Σd²/2N over every trial and axis is set against the same S of each of the K noise replicas (the
same trials re-flown with the file's noise, each through the closed loop): the replicas are the
file's noise as the logs would show it, so whatever the closed loop and the estimator add to the
IMU's own noise is in both. The σ ratio is √(S_logs / mean S_replica); its interval comes from
the replicas' own spread of log S (the logs are one more draw, so the prediction's
√(1 + 1/K) and Student's t of K − 1 degrees of freedom).

A quieter reading can also be a filter (an IMU low-pass smooths the noise as well as the
signal); a filter colours the noise, which white noise of another level does not. The shape is
the lag-1 autocorrelation of d (−½ for white noise), set against the replicas' in the same way:
where it stands out (|z| ≥ SHAPE_Z), the logs' noise is not the file's at another level, and
the measured level is not used (the library's IMU filter is then a candidate like any other).

Where a sensor's ratio interval excludes 1 and its shape is the file's, the diagnosis flies the
noise replicas again with that sensor's σ times the ratio (``resim.TrialSetup.noise_scale``)
before any effect is ranked, and the calibrated model carries the measured levels.
"""

from __future__ import annotations

import math

import numpy as np

SETTLE = 0.05  # s after the re-simulation's start: the replica's estimator start settles
MARGIN = 0.03  # s before first contact: the approach's last samples can hold the rising edge
SHAPE_Z = 4.0  # |z| of the noise's lag-1 autocorrelation against the replicas': coloured noise
SENSORS = ("accel", "gyro")
LEVEL = 0.95  # the ratio's interval


def min_replicas() -> int:
    """The fewest noise replicas whose band the diagnosis can stand on: the ratio interval and
    each trial's prediction test (``residuals.predictive_z``) use Student's t of K − 1 degrees
    of freedom with the prediction's √(1 + 1/K); below this K their 95 % quantile is more than
    twice the normal's 1.96 (a band of K replicas then cannot tell a trial or a noise level 2 σ
    off from noise). K = 3: 4.97 = 2.5×; K = 4: 3.56 = 1.8×."""
    from scipy import stats

    z = float(stats.norm.ppf(0.5 + LEVEL / 2))
    k = 2
    while float(stats.t.ppf(0.5 + LEVEL / 2, k - 1)) * math.sqrt(1.0 + 1.0 / k) > 2.0 * z:
        k += 1
    return k


def check_replicas(replicas: int) -> None:
    """ValueError (one line) when ``replicas`` is below what the noise band needs."""
    need = min_replicas()
    if replicas < need:
        raise ValueError(
            f"--replicas {replicas}: the noise band needs at least {need} noise replicas per "
            f"trial (with fewer, Student's t of K − 1 degrees of freedom puts its 95 % "
            f"quantile beyond twice the normal's: no trial or noise level can be told from "
            f"noise); allowed {need} or more [6]"
        )


def _window_sums(log, t_lo: float, t_hi: float) -> dict[str, tuple[float, float, int]]:
    """Per sensor over ``[t_lo, t_hi]``: (Σ d², Σ d[k]·d[k+1], number of d) over the axes."""
    m = (log.imu_t >= t_lo) & (log.imu_t <= t_hi)
    out = {}
    for sensor, x in (("accel", log.accel[m]), ("gyro", log.gyro[m])):
        if len(x) < 4:
            out[sensor] = (0.0, 0.0, 0)
            continue
        d = np.diff(x, axis=0)
        d = d[np.all(np.isfinite(d), axis=1)]
        out[sensor] = (float(np.sum(d**2)), float(np.sum(d[1:] * d[:-1])), int(d.size))
    return out


def _pooled(sums: list[dict]) -> dict[str, tuple[float, float]]:
    """(S, ρ) per sensor pooled over trials: S = Σd²/2N (σ² of white noise), ρ the lag-1
    autocorrelation of d (−½ for white noise)."""
    out = {}
    for s in SENSORS:
        ss = sum(x[s][0] for x in sums)
        cross = sum(x[s][1] for x in sums)
        n = sum(x[s][2] for x in sums)
        out[s] = (ss / (2 * n), cross / ss) if n and ss > 0 else (math.nan, math.nan)
    return out


def measure(windows: list[tuple[float, float]], logs: list, replicas: list[list]) -> dict:
    """The noise check of a trial set: ``windows`` each trial's quiet window (s, its clock),
    ``logs`` the real logs, ``replicas[i]`` trial i's K noise replicas (``TrialLog``s on the
    same clock). Returns per sensor the σ ratio, its interval, the shape's z, and which levels
    to use (``used``: the ratio, or 1 where it cannot be told from 1 or the shape is not the
    file's), with the explanation."""
    from scipy import stats

    real = _pooled([_window_sums(log, *w) for log, w in zip(logs, windows, strict=True)])
    k = min(len(r) for r in replicas) if replicas else 0
    reps = [
        _pooled([_window_sums(replicas[i][j], *w) for i, w in enumerate(windows)]) for j in range(k)
    ]
    sensors, used, notes = {}, {}, []
    for s in SENSORS:
        level, shape = real[s]
        rep_levels = np.array([r[s][0] for r in reps])
        rep_shapes = np.array([r[s][1] for r in reps])
        ok = k >= 2 and math.isfinite(level) and level > 0 and np.all(rep_levels > 0)
        if not ok:
            sensors[s] = {"ratio": math.nan, "ci95": [math.nan, math.nan], "shape": shape,
                          "shape_replicas": math.nan, "shape_z": math.nan}  # fmt: skip
            used[s] = 1.0
            notes.append(f"the {s} noise cannot be measured (too few quiet samples)")
            continue
        logs_ = np.log(rep_levels)
        half = (
            float(stats.t.ppf(0.5 + LEVEL / 2, k - 1))
            * float(np.std(logs_, ddof=1))
            * (math.sqrt(1.0 + 1.0 / k))
        )
        log_ratio = math.log(level) - float(np.mean(logs_))
        ratio = math.exp(log_ratio / 2)
        ci = [math.exp((log_ratio - half) / 2), math.exp((log_ratio + half) / 2)]
        sd = float(np.std(rep_shapes, ddof=1))
        from sitl.gap.residuals import t_as_normal

        t_shape = (shape - float(np.mean(rep_shapes))) / max(sd * math.sqrt(1 + 1 / k), 1e-12)
        z_shape = t_as_normal(t_shape, k - 1)
        sensors[s] = {"ratio": ratio, "ci95": ci, "shape": shape,
                      "shape_replicas": float(np.mean(rep_shapes)),
                      "shape_z": z_shape}  # fmt: skip
        differs = not ci[0] <= 1.0 <= ci[1]
        if differs and abs(z_shape) >= SHAPE_Z:
            used[s] = 1.0
            notes.append(
                f"the {s} reads {ratio:.2f}× the file's noise, but its sample-to-sample "
                f"correlation is not the file's white noise's (z {z_shape:+.1f}, |z| ≥ "
                f"{SHAPE_Z:g}: a filter or another colour of noise): the file's level is kept "
                "and left for the effects to explain"
            )
        elif differs:
            used[s] = ratio
            notes.append(f"the {s} noise is {ratio:.2f}× the file's ({100 * LEVEL:.0f} % "
                         f"interval {ci[0]:.2f}–{ci[1]:.2f}): the replicas fly the measured "
                         "level")  # fmt: skip
        else:
            used[s] = 1.0
    if not notes:
        notes.append("the logs' IMU noise is the vehicle file's within its interval: the "
                     "file's levels are used")  # fmt: skip
    return {
        "window": f"{SETTLE * 1e3:g} ms after each re-simulation's start to {MARGIN * 1e3:g} ms "
        "before first contact",
        "replicas": k,
        "sensors": sensors,
        "used": used,
        "explanation": "; ".join(notes),
    }


def quiet_window(setup, t_c: float) -> tuple[float, float]:
    """A trial's quiet window on its log's clock (s)."""
    return setup.t0 + SETTLE, t_c - MARGIN
