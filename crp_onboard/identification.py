"""Collision Identification (thesis §5.2): detect the collision, estimate the wall normal.

Per sample, with q̂ the autopilot's attitude estimate and ã_acc the accelerometer:

    â = q̂ ⊙ ã_acc + g                                                   (5.1), NED
    flag rises when ‖[â_X, â_Y]‖ > threshold (1 g)                       (5.2)
    ê_N = [â_X, â_Y] / ‖[â_X, â_Y]‖  at t_D                              (5.3)

and optionally the lever-arm corrected acceleration for (5.3) only, with r_S the IMU position
from the CM (FRD), Ω̂ = q̂ ⊙ ω̂ and Ω̂̇ = q̂ ⊙ ω̂̇ (ω̂̇ by differencing the gyro over one sample):

    â' = â + Ω̂̇ × (q̂ ⊙ (−r_S)) + Ω̂ × (Ω̂ × (q̂ ⊙ (−r_S)))                 (5.4)

The flag rises at most once per spike: after it has risen, it can rise again only once the
spike is over and the flag has been cleared by a successful recovery (:meth:`clear`). The
thesis detector's wall normal is (5.3) of â (or of (5.4)'s â') at t_D, as printed; the robust
detector's is (5.3) of its change, of (5.4)'s CM acceleration, at the sample after t_D
(:meth:`RobustDetector.wall_vector`; ``collision_detected`` then carries t_D one sample late).

Two detectors decide what a spike is (``detector`` in params/pipeline.toml):

``"thesis"`` — (5.2) as printed: ‖[â_X, â_Y]‖ > 1 g. With the thesis's Q_acc taken as white
noise at 200 Hz this fires on noise alone every ~33 s of hover, and in a Table 5–2 approach
tilted 40° (g tan ζ ≈ 0.84 g of steady horizontal acceleration) on noise before contact.

``"robust"`` (the default in pipeline.toml) — the thesis's spike test, applied to what changed:

    d_k   = â_k − m_{k−1}                     change from the recent mean m (NED, m/s²)
    m_k   = m_{k−1} + α_m c_k d_k             α = 1 − exp(−Δt/τ), τ_m = 0.1 s
    C_h   = P R̂ (Q̂ + σ_f² I) R̂ᵀ Pᵀ           the horizontal noise covariance at this attitude
    Q̂_k   = Q̂_{k−1} + α_Q (c_k² e eᵀ − Q̂)    running body-frame covariance, e = R̂ᵀ d_k, τ_Q = 2 s
    spike ⇔ ‖d_h‖ > floor (0.9 g)  and  d_hᵀ C_h⁻¹ d_h > n_σ² (5.5²)
            and |d_Z| ≤ r_v ‖d_h‖ (0.6)  and  tilt(q̂) ≤ 60°
            and no ground impact in the last impact_hold (0.5 s), an impact being a sample with
            −d_Z > floor, |d_Z| > r_v ‖d_h‖ and d_Z² > n_σ² σ_Z² (σ_Z² = R̂_Z (Q̂ + σ_f² I) R̂_Zᵀ)

with R̂ the rotation of q̂, P the projection on NED X, Y, and c_k ≤ 1 clipping a sample's
update to 4 σ: an outlier moves the estimates by a bounded step, yet a noise level above the
estimate still raises it. While they start, the estimates are running averages of the quiet
samples (within 3 σ); a louder one moves them only at their time constants.
The mean is not updated during a spike, so the change of a collision is measured from before it
for as long as it lasts; the noise estimate learns from a spike only at its time constant and
clipped, which a collision of a few tens of ms barely moves, but which keeps a vehicle noisier
than the prior from locking the estimate out. Why each part, with the numbers of
``benchmarks/bench_detection.py``
(docs/detection.md has the tables):

* the change from a 0.1 s mean, not â itself: the steady g tan ζ of a tilted approach (up to
  1 g in Table 5–2) and an attitude-estimate bias do not count toward the spike, so a
  collision is detected as soon as its own force exceeds the threshold, whatever the vehicle
  was doing before; with Q_acc noise the thesis test fires before contact in half of the
  Table 5–2 approaches, this one in none;
* n_σ = 5.5 σ of the measured noise, as a Mahalanobis distance (the noise is far from
  isotropic: Q_acc's horizontal σ are 2.6 and 0.8 m/s² along its principal axes): a Gaussian
  exceeds it with probability exp(−n_σ²/2) = 2.7e-7 per sample, 0.19 per hour at 200 Hz; one
  in 10 simulated hours of hover with Q_acc noise, none in 10 h with our vibration model and in
  5 h each at 2× and 4× it;
* the floor of 0.9 g: on the quiet real 222 Hz PX4 hover of ../shared/reallogs the largest
  change in the air is 0.70 g (touch-and-go in a 0.4 m hover) at up to 14.5 σ of its low noise:
  there the floor, not the σ test, is what holds (0.5 g would fire five times); on the
  high-vibration 202 Hz one the change reaches 1.31 g but at most 4.5 σ of its noise: there the
  σ test holds; 1 g would put the Table 5–2 median delay at 5.0 ms, 0.9 g gives 4.4–4.9 ms;
* the vertical ratio 0.6: a ground impact is vertical in the level frame (real touchdowns give
  |d_Z|/‖d_h‖ = 0.75–0.95 at the sample that would fire); at a wall the change is horizontal
  (≤ 0.45 at detection over 1000 noise-free Table 5–2 collisions);
* the tilt limit 60°: beyond it a flip or crash is under way (the real crash logs fire there),
  outside the envelope of Table 5–2 (|pitch| ≤ 45°, |roll| ≤ 15°);
* the ground-impact hold: a touchdown, a drop or a crash starts with the ground pushing the
  vehicle up (the change is vertical and upward, beyond the floor and the vertical noise); its
  bounce and tip-over then give horizontal spikes that pass every other rule. On the real
  ArduCopter hard landings and crashes they come 19–81 ms after that first vertical sample, so
  0.5 s holds them all off; a wall gives no such sample before its own horizontal change.

The recent mean starts from the first sample (and again after ``restart_after`` s without one);
the covariance starts from ``noise_prior`` (Q_acc) weighted as ``prior_samples`` samples. A
vehicle noisier than the prior is learnt in about a second; until then a cold start on a
vibrating vehicle can fire (the benchmark counts it: 8 in 120 cold starts at 1× our vibration
model, 69 in 60 at 2×, 591 in 60 at 4×). So while detection is gated off (on the ground,
disarmed), feed the node :meth:`CollisionIdentification.observe`: the estimates learn, the flag
cannot rise.
"""

from __future__ import annotations

import math

import numpy as np

from crp_onboard import topics
from crp_onboard.bus import Bus
from crp_onboard.frames import G, apply, rotation_matrix
from crp_onboard.messages import CollisionDetected, DetectionFlag, Sample
from crp_onboard.params import IdentificationParams

DETECTORS = ("thesis", "robust")
_CLIP_SIGMAS2 = 16.0  # (4 σ)²: a sample beyond it updates the estimates as if it were at 4 σ
_QUIET_SIGMAS2 = 9.0  # (3 σ)²: within it a sample may update the starting estimates at once


def inertial_acceleration(s: Sample) -> np.ndarray:
    """â by (5.1), NED m/s² (the sample's own, computed once: ``Sample.accel_ned``)."""
    return s.accel_ned


def cm_acceleration(s: Sample, a_hat, gyro_before, dt: float, imu_position) -> np.ndarray:
    """â' by (5.4), NED m/s²: the CM acceleration from the IMU's â (5.1), with ω̂̇ by
    differencing the gyro over the ``dt`` s since ``gyro_before`` (rad/s, FRD):
    â' = â + Ω̂̇ × r + Ω̂ × (Ω̂ × r), with Ω̂ = q̂ ⊙ ω̂, Ω̂̇ = q̂ ⊙ ω̂̇ and r = q̂ ⊙ (−r_S)."""
    rot = s.rotation
    g0, g1, g2 = s.gyro.tolist() if isinstance(s.gyro, np.ndarray) else s.gyro
    b0, b1, b2 = gyro_before.tolist() if isinstance(gyro_before, np.ndarray) else gyro_before
    x, y, z = imu_position
    w0, w1, w2 = apply(rot, (g0, g1, g2))  # Ω̂
    d0, d1, d2 = apply(rot, ((g0 - b0) / dt, (g1 - b1) / dt, (g2 - b2) / dt))  # Ω̂̇
    r0, r1, r2 = apply(rot, (-x, -y, -z))  # q̂ ⊙ (−r_S)
    c0, c1, c2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0  # Ω̂ × r
    return np.array((
        a_hat[0] + (d1 * r2 - d2 * r1) + (w1 * c2 - w2 * c1),
        a_hat[1] + (d2 * r0 - d0 * r2) + (w2 * c0 - w0 * c2),
        a_hat[2] + (d0 * r1 - d1 * r0) + (w0 * c1 - w1 * c0),
    ))  # fmt: skip


class ThesisDetector:
    """(5.2) as printed: a spike while ‖[â_X, â_Y]‖ > threshold."""

    def __init__(self, p: IdentificationParams):
        self.threshold = p.threshold_g * G

    def spike(self, time_usec: int, a_hat, q, rotation=None) -> bool:
        return math.hypot(a_hat[0], a_hat[1]) > self.threshold

    def wall_vector(self, a_hat, a_cm, lever_arm: bool):
        """What (5.3) normalizes, NED m/s²: â itself, or (5.4)'s â' with ``lever_arm``, as
        printed."""
        return a_cm if lever_arm else a_hat


class RobustDetector:
    """The thesis's spike test on the change from the recent mean, against the measured noise
    (module docstring). Plain floats: it runs every sample on a small board."""

    def __init__(self, p: IdentificationParams):
        self.p = p
        self.floor2 = (p.floor_g * G) ** 2
        self.sigmas2 = p.noise_sigmas**2
        self.noise_floor2 = p.noise_floor**2
        self.cos_max_tilt = math.cos(p.max_tilt)
        self.cov = [[float(v) for v in row] for row in p.noise_prior]  # Q̂, (m/s²)², FRD
        self.mean: list[float] | None = None  # m, NED m/s²
        self.samples = 0  # since the mean (re)started
        self.noise_samples = 0  # in the covariance (never restarted)
        self.last_time: int | None = None
        self.distance2 = 0.0  # d_hᵀ C_h⁻¹ d_h of the last sample
        self.hold_until = -(2**62)  # µs: no spike before it (after a ground impact)
        self.impact_usec: int | None = None  # the last ground impact's sample
        self.hold_us = round(p.impact_hold * 1e6)
        self.change = (0.0, 0.0, 0.0)  # d of the last sample, NED m/s²

    def spike(self, time_usec: int, a_hat, q, rotation=None) -> bool:
        """Whether this sample is a spike; ``rotation``: R(q̂) if already known."""
        p = self.p
        a0, a1, a2 = a_hat.tolist() if isinstance(a_hat, np.ndarray) else map(float, a_hat)
        dt = 0.0 if self.last_time is None else (time_usec - self.last_time) * 1e-6
        self.last_time = time_usec
        if self.mean is None or dt > p.restart_after:
            self.mean, self.samples = [a0, a1, a2], 0
        m = self.mean
        d0, d1, d2 = a0 - m[0], a1 - m[1], a2 - m[2]
        d = self.change = (d0, d1, d2)
        h2 = d0 * d0 + d1 * d1
        r = rotation_matrix(q) if rotation is None else rotation
        (r00, r01, r02), (r10, r11, r12), (_, _, r22) = r
        (c00_, c01_, c02_), (c10_, c11_, c12_), (c20_, c21_, c22_) = self.cov
        # C_h = P R Q Rᵀ Pᵀ + σ_f² I: rows X, Y of R times Q times their transpose
        q0 = r00 * c00_ + r01 * c10_ + r02 * c20_
        q1 = r00 * c01_ + r01 * c11_ + r02 * c21_
        q2 = r00 * c02_ + r01 * c12_ + r02 * c22_
        c00 = q0 * r00 + q1 * r01 + q2 * r02 + self.noise_floor2
        c01 = q0 * r10 + q1 * r11 + q2 * r12
        q0 = r10 * c00_ + r11 * c10_ + r12 * c20_
        q1 = r10 * c01_ + r11 * c11_ + r12 * c21_
        q2 = r10 * c02_ + r11 * c12_ + r12 * c22_
        c11 = q0 * r10 + q1 * r11 + q2 * r12 + self.noise_floor2
        det = c00 * c11 - c01 * c01
        dist2 = (c11 * d0 * d0 - 2.0 * c01 * d0 * d1 + c00 * d1 * d1) / det
        self.distance2 = dist2
        vertical = abs(d2) > p.vertical_ratio * math.sqrt(h2)
        if vertical and d2 < 0.0 and d2 * d2 > self.floor2:
            # pushed up beyond the floor: a ground impact if it also stands out of the vertical
            # noise (σ_z² = R_z Q̂ R_zᵀ + σ_f²); its aftermath (bounce, tip-over) is no wall
            (c00_, c01_, c02_), (c10_, c11_, c12_), (c20_, c21_, c22_) = self.cov
            r20, r21 = r[2][0], r[2][1]
            var_z = self.noise_floor2 + (
                r20 * (c00_ * r20 + c01_ * r21 + c02_ * r22)
                + r21 * (c10_ * r20 + c11_ * r21 + c12_ * r22)
                + r22 * (c20_ * r20 + c21_ * r21 + c22_ * r22)
            )
            if d2 * d2 > self.sigmas2 * var_z:
                self.hold_until = time_usec + self.hold_us
                self.impact_usec = time_usec
        spike = (
            self.samples > 0
            and h2 > self.floor2
            and dist2 > self.sigmas2
            and not vertical
            and r22 >= self.cos_max_tilt  # R_zz = cos(tilt)
            and time_usec > self.hold_until
        )
        if not spike:
            self._learn(d, dist2, r, dt)
        else:  # the noise level only, slowly and clipped: no lock-out when it exceeds the prior
            self._learn_noise(d, dist2, r, 1.0 - math.exp(-dt / p.noise_time_constant))
        return spike

    def wall_vector(self, a_hat, a_cm, lever_arm: bool, mean=None):
        """What (5.3) normalizes, NED m/s²: the collision's own CM acceleration, (5.4)'s â' less
        the recent mean it was detected against (whatever ``lever_arm`` says).

        The mean holds what the vehicle was doing before the wall, the g tan ζ of a tilted
        approach (up to 1 g in Table 5–2), which (5.3) of â would add to the wall's: at the
        first sample where the change exceeds the floor, a steep approach's tilt still cancels
        most of the contact's acceleration and ê_N of â points anywhere (errors of 45–165° in
        the ζ > 28° failures of the Monte Carlo, docs/recovery.md). The impact's angular
        acceleration at the IMU's lever arm r_S (tens of rad/s² × 5 cm) is also a change, not
        the wall's: (5.4) removes it (the mean, taken before the impact, has none)."""
        m = mean if mean is not None else self.mean if self.mean is not None else (0.0, 0.0, 0.0)
        return np.array([a_cm[0] - m[0], a_cm[1] - m[1], a_cm[2] - m[2]])

    def _learn(self, d, dist2: float, r, dt: float) -> None:
        """Update the recent mean and the noise covariance with one sample that is not a spike.

        A quiet sample (within 3 σ) updates both at once with running averages while they start
        (the level is learnt fast); any other one only at their time constants and clipped to
        4 σ, so a collision building up under the threshold right after a start (a campaign
        begins at the wall) does not teach the detector that it is noise, yet a vehicle noisier
        than the prior still raises the estimate by up to 4% a sample."""
        p = self.p
        self.samples += 1
        self.noise_samples += 1
        a_m = 1.0 - math.exp(-dt / p.mean_time_constant)
        a_q = 1.0 - math.exp(-dt / p.noise_time_constant)
        if dist2 <= _QUIET_SIGMAS2:
            a_m = max(a_m, 1.0 / (self.samples + 1))
            a_q = max(a_q, 1.0 / (self.noise_samples + p.prior_samples))
        elif dist2 > _CLIP_SIGMAS2:
            k = math.sqrt(_CLIP_SIGMAS2 / dist2)
            d = (k * d[0], k * d[1], k * d[2])
        m = self.mean
        m[0] += a_m * d[0]
        m[1] += a_m * d[1]
        m[2] += a_m * d[2]
        self._learn_noise(d, min(dist2, _CLIP_SIGMAS2), r, a_q)

    def _learn_noise(self, d, dist2: float, r, a_q: float) -> None:
        """Q̂ ← Q̂ + a_q (c² e eᵀ − Q̂), e = R̂ᵀ d, with d clipped to 4 σ."""
        k = 1.0 if dist2 <= _CLIP_SIGMAS2 else math.sqrt(_CLIP_SIGMAS2 / dist2)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
        d0, d1, d2 = d
        e0 = k * (r00 * d0 + r10 * d1 + r20 * d2)  # FRD
        e1 = k * (r01 * d0 + r11 * d1 + r21 * d2)
        e2 = k * (r02 * d0 + r12 * d1 + r22 * d2)
        c0, c1, c2 = self.cov
        # the upper triangle, mirrored (Q̂ stays exactly symmetric)
        c0[0] += a_q * (e0 * e0 - c0[0])
        c0[1] += a_q * (e0 * e1 - c0[1])
        c0[2] += a_q * (e0 * e2 - c0[2])
        c1[1] += a_q * (e1 * e1 - c1[1])
        c1[2] += a_q * (e1 * e2 - c1[2])
        c2[2] += a_q * (e2 * e2 - c2[2])
        c1[0], c2[0], c2[1] = c0[1], c0[2], c1[2]

    def noise_std(self) -> np.ndarray:
        """σ of the running noise estimate per body axis, m/s² (for status and tests)."""
        return np.sqrt(np.diag(np.array(self.cov)))


def make_detector(p: IdentificationParams) -> ThesisDetector | RobustDetector:
    if p.detector == "thesis":
        return ThesisDetector(p)
    if p.detector == "robust":
        return RobustDetector(p)
    raise ValueError(f"detector {p.detector!r}: allowed {', '.join(DETECTORS)}")


class CollisionIdentification:
    """Subscribes to ``sample``; publishes ``detection_flag`` every sample and
    ``collision_detected`` at t_D. Subscribe ``recovered`` messages to :meth:`clear`."""

    def __init__(self, bus: Bus, params: IdentificationParams):
        self.bus = bus
        self.p = params
        self.detector = make_detector(params)
        self.flag = False
        self.in_spike = False  # a spike since the last sample that was not one
        self._last_gyro: np.ndarray | None = None
        self._last_time = 0
        self._pending: tuple | None = None  # (t_D, â, a_wall) while ê_N waits a sample
        self._pending_mean: tuple = (0.0, 0.0, 0.0)  # the robust detector's mean at t_D
        bus.subscribe(topics.SAMPLE, self.on_sample)

    def inertial_acceleration(self, s: Sample) -> np.ndarray:
        """â by (5.1), NED m/s²."""
        return inertial_acceleration(s)

    def lever_arm_corrected(self, s: Sample, a_hat: np.ndarray) -> np.ndarray:
        """â' by (5.4), NED m/s²: the CM acceleration from the IMU's."""
        if self._last_gyro is None or s.time_usec <= self._last_time:
            return a_hat
        dt = (s.time_usec - self._last_time) * 1e-6
        return cm_acceleration(s, a_hat, self._last_gyro, dt, self.p.imu_position)

    def observe(self, s: Sample) -> None:
        """A sample while detection is gated off (landed, disarmed, poor stream): the detector
        learns from it (the recent mean, the noise) but the flag cannot rise. Fed this way on
        the ground, the robust detector meets take-off with its estimates settled. The spike
        latch is left open: a collision under way when detection re-arms (after a stream gap,
        say) is flagged on its first armed sample."""
        self.detector.spike(s.time_usec, s.accel_ned, s.q, s.rotation)
        self.in_spike = False
        self._last_gyro, self._last_time = s.gyro, s.time_usec

    def on_sample(self, s: Sample) -> None:
        a_hat = s.accel_ned  # (5.1)
        horizontal = math.hypot(a_hat[0], a_hat[1])
        pending = self._pending
        spike = self.detector.spike(s.time_usec, a_hat, s.q, s.rotation)
        if pending is not None:  # the robust detector's ê_N, from the sample after t_D
            self._pending = None
            t_d, a_hat_d, a_wall_d = pending
            a_next = self.detector.wall_vector(a_hat, self.lever_arm_corrected(s, a_hat), True,
                                               mean=self._pending_mean)  # fmt: skip
            if math.hypot(a_next[0], a_next[1]) >= self.detector.floor2**0.5:
                a_wall_d = a_next  # the contact still on: its first full sample
            self._publish_detection(t_d, a_hat_d, a_wall_d)
        elif spike and not self.in_spike and not self.flag:
            a_cm = self.lever_arm_corrected(s, a_hat)
            a_wall = self.detector.wall_vector(a_hat, a_cm, self.p.lever_arm)
            self.flag = True
            if isinstance(self.detector, RobustDetector):
                # The flag rises now (t_D); ê_N waits one sample: the contact's force at t_D is
                # the small start of its rise, whose direction the impact's first millisecond
                # (the bumper's friction, the lever arm's rotation) still turns by up to 50°
                # in the Monte Carlo's steep trials; one sample later it is the wall's (median
                # error 8° against 13° with noise, docs/recovery.md)
                self._pending = (s.time_usec, a_hat, a_wall)
                self._pending_mean = tuple(self.detector.mean)
            else:
                self._publish_detection(s.time_usec, a_hat, a_wall)
        self.in_spike = spike
        self._last_gyro, self._last_time = s.gyro, s.time_usec
        self.bus.publish(topics.DETECTION_FLAG, DetectionFlag(s.time_usec, self.flag, horizontal))

    def _publish_detection(self, t_d: int, a_hat, a_wall) -> None:
        """``collision_detected`` for t_D (â at t_D), with ê_N by (5.3) of ``a_wall``."""
        h = math.hypot(a_wall[0], a_wall[1])
        if h == 0.0:  # (5.4) cancelled the spike entirely: keep (5.1)'s direction
            a_wall, h = a_hat, math.hypot(a_hat[0], a_hat[1])
        if h == 0.0:  # "robust" on a change with â itself level: no direction to give
            h, a_wall = 1.0, np.array([*self._change_direction(), 0.0])
        e_n = np.array([a_wall[0] / h, a_wall[1] / h, 0.0])  # (5.3)
        self.bus.publish(topics.COLLISION_DETECTED, CollisionDetected(t_d, e_n, a_hat, a_wall))

    def _change_direction(self) -> tuple[float, float]:
        d = getattr(self.detector, "change", (1.0, 0.0, 0.0))
        n = math.hypot(d[0], d[1]) or 1.0
        return d[0] / n, d[1] / n

    def clear(self, _message=None) -> None:
        """Successful recovery: the flag goes back to 0 (it rises again on the next spike)."""
        self.flag = False
