"""The attitude controller of §3.1.2: PID on roll and pitch, PI on yaw rate.

Gains are per unit inertia (moment = I_ii × gain × error), so one set serves both vehicles.
Angles are Z-Y-X Euler (rad); rates are FRD body rates (rad/s); moments N·m in FRD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.control.pid import Pid


def wrap_pi(a: float) -> float:
    """Angle wrapped to [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class AttitudeGains:
    roll: tuple[float, float, float]  # kp (1/s²), ki (1/s³), kd (1/s)
    pitch: tuple[float, float, float]
    yaw_rate: tuple[float, float]  # kp (1/s), ki (1/s²)
    integral_limit: float  # rad·s


class AttitudePid:
    """Desired roll, pitch (rad) and yaw rate (rad/s) to a body moment (N·m, FRD)."""

    def __init__(self, gains: AttitudeGains, inertia: np.ndarray):
        lim = gains.integral_limit
        self.roll = Pid(*gains.roll, i_limit=lim)
        self.pitch = Pid(*gains.pitch, i_limit=lim)
        self.yaw_rate = Pid(gains.yaw_rate[0], gains.yaw_rate[1], 0.0, i_limit=lim)
        self.inertia_diag = np.diag(inertia).copy()
        self._inertia = self.inertia_diag.tolist()

    def update(self, roll_sp, pitch_sp, yaw_rate_sp, euler, rates, dt) -> np.ndarray:
        return np.array(self.moment(roll_sp, pitch_sp, yaw_rate_sp, euler, rates, dt))

    def moment(self, roll_sp, pitch_sp, yaw_rate_sp, euler, rates, dt) -> tuple:
        """:meth:`update`'s moment as three floats (for a caller that reads them one by one)."""
        roll, pitch, _ = euler
        p, q, r = rates
        ax = self.roll.update(wrap_pi(roll_sp - roll), -p, dt)
        ay = self.pitch.update(wrap_pi(pitch_sp - pitch), -q, dt)
        az = self.yaw_rate.update(yaw_rate_sp - r, 0.0, dt)
        i_x, i_y, i_z = self._inertia
        return i_x * ax, i_y * ay, i_z * az
