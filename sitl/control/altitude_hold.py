"""Double-loop PID altitude hold of §3.1.2: height error → climb-rate setpoint → thrust.

Heights are positive up (h = −z_NED). The collective thrust is tilt-compensated by
1/(cos φ cos θ) down to ``c₀ = min_tilt_cos``. Below c₀ the compensation tapers linearly to no
thrust at 90° of tilt, and there is none beyond: a vehicle knocked on its side or upside down by
a collision cannot hold altitude with thrust, and pushing harder would only drive it into the
ground. The taper keeps the command continuous in the tilt.
"""

from __future__ import annotations

from dataclasses import dataclass

from sitl.control.pid import Pid


@dataclass
class AltitudeGains:
    height: tuple[float, float, float]  # kp (1/s), ki (1/s²), kd (-)
    climb_rate: tuple[float, float, float]  # kp (1/s), ki (1/s²), kd (-)
    max_climb_rate: float  # m/s
    integral_limit: float
    min_tilt_cos: float


class AltitudeHold:
    def __init__(self, gains: AltitudeGains, mass: float, gravity: float, height_sp: float):
        self.outer = Pid(*gains.height, i_limit=gains.integral_limit)
        self.inner = Pid(*gains.climb_rate, i_limit=gains.integral_limit)
        self.g = gains
        self.mass = mass
        self.gravity = gravity
        self.height_sp = height_sp
        self._last_climb: float | None = None

    def update(self, z_ned: float, vz_ned: float, tilt_cos: float, dt) -> float:
        """Collective thrust (N) from NED z (m), vz (m/s) and cos φ cos θ.

        Both D terms act on the measurement (no kick on setpoint steps); the inner one
        differences the climb rate over the control period, as a discrete PID does.
        """
        h, h_dot = -z_ned, -vz_ned
        h_ddot = 0.0 if self._last_climb is None else (h_dot - self._last_climb) / dt
        self._last_climb = h_dot
        climb_sp = self.outer.update(self.height_sp - h, -h_dot, dt)
        top = self.g.max_climb_rate
        if -top > climb_sp:  # min(max(climb_sp, -top), top), as comparisons
            climb_sp = -top
        if top < climb_sp:
            climb_sp = top
        accel_up = self.inner.update(climb_sp - h_dot, -h_ddot, dt)
        c0 = self.g.min_tilt_cos
        gain = 1.0 / tilt_cos if tilt_cos >= c0 else max(tilt_cos, 0.0) / (c0 * c0)
        return max(self.mass * (self.gravity + accel_up) * gain, 0.0)
