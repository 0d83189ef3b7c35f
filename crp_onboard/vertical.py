"""The vertical velocity change since a collision, from the IMU alone (for Re-orientation).

The thesis leaves vertical velocity to further sensing (§5.4); over the fraction of a second a
recovery lasts, integrating the CM's vertical acceleration is accurate enough to damp the fall.
The CM acceleration is (5.1) with the lever-arm terms of (5.4) (the IMU sits r_S from the CM,
and a tumbling vehicle's centripetal acceleration there is several m/s²):

    a = q̂ ⊙ ã_acc + g + Ω̂̇ × (q̂ ⊙ (−r_S)) + Ω̂ × (Ω̂ × (q̂ ⊙ (−r_S)))      NED, m/s²

and v_Z(t) = v_Z(t_D) + ∫ a_Z dt, with v_Z(t_D) = 0: before the collision the vehicle held its
altitude, and the impact is horizontal.
"""

from __future__ import annotations

import numpy as np

from crp_onboard.identification import cm_acceleration, inertial_acceleration
from crp_onboard.messages import Sample


class VerticalVelocity:
    """v_Z (NED: > 0 falling), m/s, since :meth:`reset`."""

    def __init__(self, imu_position):
        self.r_s = np.asarray(imu_position, dtype=float)  # m, FRD from the CM
        self.v = 0.0
        self._last: Sample | None = None

    def reset(self, s: Sample) -> None:
        self.v = 0.0
        self._last = s

    def update(self, s: Sample) -> float:
        last = self._last
        if last is None or s.time_usec <= last.time_usec:
            self._last = s
            return self.v
        dt = (s.time_usec - last.time_usec) * 1e-6
        a = cm_acceleration(s, inertial_acceleration(s), last.gyro, dt, self.r_s)
        self.v += float(a[2]) * dt
        self._last = s
        return self.v
