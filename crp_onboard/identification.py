"""Collision Identification (thesis §5.2): detect the collision, estimate the wall normal.

Per sample, with q̂ the autopilot's attitude estimate and ã_acc the accelerometer:

    â = q̂ ⊙ ã_acc + g                                                   (5.1), NED
    flag rises when ‖[â_X, â_Y]‖ > threshold (1 g)                       (5.2)
    ê_N = [â_X, â_Y] / ‖[â_X, â_Y]‖  at t_D                              (5.3)

and optionally the lever-arm corrected acceleration for (5.3) only, with r_S the IMU position
from the CM (FRD), Ω̂ = q̂ ⊙ ω̂ and Ω̂̇ = q̂ ⊙ ω̂̇ (ω̂̇ by differencing the gyro over one sample):

    â' = â + Ω̂̇ × (q̂ ⊙ (−r_S)) + Ω̂ × (Ω̂ × (q̂ ⊙ (−r_S)))                 (5.4)

Detection always uses (5.1), as the thesis does. The flag rises at most once per spike: after it
has risen, it can rise again only once the horizontal acceleration has fallen back below the
threshold and the flag has been cleared by a successful recovery (:meth:`clear`).
"""

from __future__ import annotations

import math

import numpy as np

from crp_onboard.bus import Bus
from crp_onboard.frames import GRAVITY_NED, G, cross, rotate
from crp_onboard.messages import CollisionDetected, DetectionFlag, Sample
from crp_onboard.params import IdentificationParams


def inertial_acceleration(s: Sample) -> np.ndarray:
    """â by (5.1), NED m/s²."""
    return rotate(s.q, s.accel) + GRAVITY_NED


def cm_acceleration(s: Sample, a_hat: np.ndarray, gyro_before, dt: float, imu_position):
    """â' by (5.4), NED m/s²: the CM acceleration from the IMU's â (5.1), with ω̂̇ by
    differencing the gyro over the ``dt`` s since ``gyro_before`` (rad/s, FRD)."""
    omega = rotate(s.q, s.gyro)  # Ω̂
    omega_dot = rotate(s.q, (s.gyro - gyro_before) / dt)  # Ω̂̇ (q̂ ⊙ ω̂̇)
    r = rotate(s.q, -np.asarray(imu_position))  # q̂ ⊙ (−r_S)
    return a_hat + cross(omega_dot, r) + cross(omega, cross(omega, r))


class CollisionIdentification:
    """Subscribes to ``sample``; publishes ``detection_flag`` every sample and
    ``collision_detected`` at t_D. Subscribe ``recovered`` messages to :meth:`clear`."""

    def __init__(self, bus: Bus, params: IdentificationParams):
        self.bus = bus
        self.p = params
        self.flag = False
        self.in_spike = False  # above threshold since the last time it was below
        self._last_gyro: np.ndarray | None = None
        self._last_time = 0
        bus.subscribe("sample", self.on_sample)

    def inertial_acceleration(self, s: Sample) -> np.ndarray:
        """â by (5.1), NED m/s²."""
        return inertial_acceleration(s)

    def lever_arm_corrected(self, s: Sample, a_hat: np.ndarray) -> np.ndarray:
        """â' by (5.4), NED m/s²: the CM acceleration from the IMU's."""
        if self._last_gyro is None or s.time_usec <= self._last_time:
            return a_hat
        dt = (s.time_usec - self._last_time) * 1e-6
        return cm_acceleration(s, a_hat, self._last_gyro, dt, self.p.imu_position)

    def on_sample(self, s: Sample) -> None:
        a_hat = self.inertial_acceleration(s)
        horizontal = math.hypot(a_hat[0], a_hat[1])
        above = horizontal > self.p.threshold_g * G  # (5.2)
        if above and not self.in_spike and not self.flag:
            a_wall = self.lever_arm_corrected(s, a_hat) if self.p.lever_arm else a_hat
            h = math.hypot(a_wall[0], a_wall[1])
            if h == 0.0:  # (5.4) cancelled the spike entirely: keep (5.1)'s direction
                a_wall, h = a_hat, horizontal
            e_n = np.array([a_wall[0] / h, a_wall[1] / h, 0.0])  # (5.3)
            self.flag = True
            self.bus.publish(
                "collision_detected", CollisionDetected(s.time_usec, e_n, a_hat, a_wall)
            )
        self.in_spike = above
        self._last_gyro, self._last_time = s.gyro, s.time_usec
        self.bus.publish("detection_flag", DetectionFlag(s.time_usec, self.flag, horizontal))

    def clear(self, _message=None) -> None:
        """Successful recovery: the flag goes back to 0 (it rises again on the next spike)."""
        self.flag = False
