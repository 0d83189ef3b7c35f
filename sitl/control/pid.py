"""A discrete PID term with anti-windup, for the §3.1.2 controllers."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Pid:
    """u = kp·e + ki·∫e dt + kd·ė, with ∫e clamped to ±``i_limit``.

    ``ė`` is supplied by the caller (usually the negative of a measured rate, which avoids the
    derivative kick of differencing a stepped setpoint).
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    i_limit: float = float("inf")
    integral: float = 0.0

    def update(self, error: float, error_rate: float, dt: float) -> float:
        # min(max(v, -lim), lim) as comparisons (the same value in every case, NaN and signed
        # zeros included: each keeps v unless the bound is strictly beyond it)
        v = self.integral + error * dt
        lim = self.i_limit
        if -lim > v:
            v = -lim
        if lim < v:
            v = lim
        self.integral = v
        return self.kp * error + self.ki * v + self.kd * error_rate

    def reset(self) -> None:
        self.integral = 0.0
