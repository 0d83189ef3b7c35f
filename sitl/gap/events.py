"""Events of a trial log: first contact from the accelerometer spike, the pre-impact state as
§4.2.3 reconstructs it, and the per-event features crp gap compares.

The same functions run on the real and on the re-simulated log, so that whatever bias a
definition has (a threshold crossing is a few ms after the true contact) is the same on both
sides and cancels in the residual. Frames NED/FRD, SI units (features in the units named).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from crp_onboard.messages import Phase
from sitl.classify import classify, inclination, inclination_many
from sitl.gap.flightlog import TrialLog
from sitl.rotations import euler_from_quat, quat_rotate_many
from sitl.vehicle import GRAVITY

SPIKE_THRESHOLD = GRAVITY  # m/s²: the 1 g of (5.2) on the horizontal inertial acceleration
ONSET_LEVEL = 0.5  # of the threshold: the onset is where the rising edge crossed half of it
CLASSIFY_WINDOW = 0.5  # s after first contact (§3.4, sitl.classify)
OMEGA_WINDOW = 0.5  # s after first contact in which the ‖ω_xy‖ peak is sought


def horizontal_acceleration(log: TrialLog) -> np.ndarray:
    """‖[a_X, a_Y]‖ (m/s²) of the inertial acceleration (5.1), â = q̂ ⊙ ã + g, per IMU sample."""
    q = _attitude_at(log, log.imu_t)
    a = quat_rotate_many(q, log.accel) + np.array([0.0, 0.0, GRAVITY])
    return np.hypot(a[:, 0], a[:, 1])


def _attitude_at(log: TrialLog, t: np.ndarray) -> np.ndarray:
    """The attitude estimate at times t: the latest ATTITUDE* sample at or before each."""
    i = np.clip(np.searchsorted(log.att_t, t + 1e-6, side="right") - 1, 0, len(log.att_t) - 1)
    return log.quaternion[i]


def first_contact(log: TrialLog, after: float = -math.inf) -> tuple[float, float]:
    """(t_C, duration) in s: the first accelerometer spike above 1 g after ``after``.

    A spike is where a 3-sample running median of the horizontal acceleration exceeds 1 g: a
    bumper contact lasts tens of milliseconds, a noise spike (Navi's Q_acc reaches 1 g once
    in ~7000 samples) one sample, of whatever size. t_C is where the rising edge crossed half
    the threshold (linear interpolation between samples); the first contact ends where the
    running median falls back below that level. (NaN, NaN) without a spike.
    """
    a = horizontal_acceleration(log)
    t = log.imu_t
    padded = np.concatenate([a[:1], a, a[-1:]])
    smooth = np.median(np.stack([padded[:-2], padded[1:-1], padded[2:]]), axis=0)
    above = np.nonzero((smooth > SPIKE_THRESHOLD) & (t > after))[0]
    if len(above) == 0:
        return math.nan, math.nan
    i = int(above[0])
    level = ONSET_LEVEL * SPIKE_THRESHOLD
    j = i if a[i] >= level else i + 1
    while j > 0 and a[j - 1] >= level:
        j -= 1
    if j == 0:
        t_c = float(t[0])
    else:  # a[j-1] < level <= a[j]
        f = (level - a[j - 1]) / (a[j] - a[j - 1])
        t_c = float(t[j - 1] + f * (t[j] - t[j - 1]))
    k = i
    while k < len(a) - 1 and smooth[k] >= level:
        k += 1
    if smooth[k] >= level:
        return t_c, math.nan
    f = (smooth[k - 1] - level) / (smooth[k - 1] - smooth[k])
    return t_c, float(t[k - 1] + f * (t[k] - t[k - 1])) - t_c


@dataclass(frozen=True)
class PreImpact:
    """The collision's initial conditions (§4.2.3), at t_C."""

    t: float  # s
    position: np.ndarray  # m NED
    velocity: np.ndarray  # m/s NED
    quaternion: np.ndarray  # estimate two samples before t_C, as §5.3.1 takes q̂
    rates: np.ndarray  # rad/s FRD
    zeta_deg: float  # inclination (3.1)
    speed: float  # Ẋ_C, m/s towards the wall
    psi_deg: float  # heading relative to the wall's inward normal


def pre_impact(log: TrialLog, t_c: float, wall_normal) -> PreImpact:
    """Position and velocity from motion capture at t_C; attitude and rates from the estimate
    two IMU samples (10 ms) before t_C, as §4.2.3 takes "the attitude estimate just prior"."""
    e_n = np.asarray(wall_normal, dtype=float)
    p = np.array([np.interp(t_c, log.pos_t, log.position[:, i]) for i in range(3)])
    v = np.array([np.interp(t_c, log.pos_t, log.velocity[:, i]) for i in range(3)])
    t_q = t_c - 0.010
    q = _attitude_at(log, np.array([t_q]))[0]
    i = int(
        np.clip(np.searchsorted(log.att_t, t_q + 1e-6, side="right") - 1, 0, len(log.att_t) - 1)
    )
    yaw = euler_from_quat(q)[2]
    wall_heading = math.atan2(-e_n[1], -e_n[0])  # the heading that faces the wall
    psi = (yaw - wall_heading + math.pi) % (2.0 * math.pi) - math.pi
    return PreImpact(
        t=t_c,
        position=p,
        velocity=v,
        quaternion=q,
        rates=log.rates[i].copy(),
        zeta_deg=math.degrees(inclination(q, e_n)),
        speed=float(-(v @ e_n)),
        psi_deg=math.degrees(psi),
    )


# name → unit: the event features of the list, per trial
FEATURES: dict[str, str] = {
    "first-contact duration": "ms",
    "peak horizontal acceleration": "m/s²",
    "omega_xy peak": "rad/s",
    "omega_xy peak time": "ms",
    "time to detection": "ms",
    "wall-normal error": "deg",
    "CRI": "",
    "response direction": "",
    "recovery time": "ms",
    "height loss": "m",
}


def features(log: TrialLog, t_c: float, duration: float, wall_normal) -> dict[str, float]:
    """The event features of one trial (units in :data:`FEATURES`; NaN where not defined).

    The response direction is the §3.4 category as a number, −2 (AB) … +2 (TB), so that it can
    be averaged and compared; detection, wall normal, CRI and recovery come from the companion's
    CRP_STATUS, when the log has it.
    """
    e_n = np.asarray(wall_normal, dtype=float)
    out = dict.fromkeys(FEATURES, math.nan)
    if not math.isfinite(t_c):
        return out
    out["first-contact duration"] = 1e3 * duration
    a = horizontal_acceleration(log)
    end = t_c + (duration if math.isfinite(duration) else 0.1)
    sel = (log.imu_t >= t_c - 0.005) & (log.imu_t <= end)
    if sel.any():
        out["peak horizontal acceleration"] = float(a[sel].max())
    sel = (log.imu_t >= t_c) & (log.imu_t <= t_c + OMEGA_WINDOW)
    if sel.any():
        w = np.hypot(log.gyro[sel, 0], log.gyro[sel, 1])
        k = int(np.argmax(w))
        out["omega_xy peak"] = float(w[k])
        out["omega_xy peak time"] = 1e3 * float(log.imu_t[sel][k] - t_c)
    sel = (log.att_t >= t_c) & (log.att_t <= t_c + CLASSIFY_WINDOW)
    if sel.sum() >= 2:
        cat = classify(inclination_many(log.quaternion[sel], e_n))
        out["response direction"] = float({"AB": -2, "AS": -1, "L": 0, "TS": 1, "TB": 2}[cat])
    t_end = t_c + CLASSIFY_WINDOW
    if log.has_status:
        st = log.status
        after = st["t"] >= t_c - 0.02
        det = np.nonzero(after & st["collision"])[0]
        if len(det):
            d = int(det[0])
            out["time to detection"] = 1e3 * (st["t"][d] - t_c)
            n = st["normal"][d]
            if np.all(np.isfinite(n)):
                cross = e_n[0] * n[1] - e_n[1] * n[0]
                out["wall-normal error"] = math.degrees(math.atan2(cross, float(e_n[:2] @ n[:2])))
            cri = np.nonzero((st["t"] >= st["t"][d]) & np.isfinite(st["cri"]))[0]
            if len(cri):
                out["CRI"] = float(st["cri"][cri[0]])
            done = np.nonzero((st["t"] > st["t"][d]) & (st["phase"] == Phase.RECOVERED))[0]
            if len(done):
                t_end = float(st["t"][done[0]])
                out["recovery time"] = 1e3 * (t_end - t_c)
    if log.pos_t[0] <= t_c and t_end <= log.pos_t[-1]:
        out["height loss"] = float(
            np.interp(t_end, log.pos_t, log.position[:, 2])
            - np.interp(t_c, log.pos_t, log.position[:, 2])
        )
    return out
