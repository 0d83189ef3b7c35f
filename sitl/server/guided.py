"""ArduCopter GUIDED's moving targets: velocity, acceleration, and position with velocity.

What SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT ask of GUIDED, once the ArduCopter personality
(``sitl.server.ardupilot``) has read the type mask and the frame, as ArduCopter's guided
sub-modes fly them. A position alone is a leg the navigator flies at the waypoint speed (as
ArduCopter's ``set_destination`` does with its waypoint controller), so it is not here. The
others drive a command point that the position controller follows:

* velocity (with an acceleration as feed-forward): the commanded velocity moves towards the
  target (which itself changes at the target acceleration) at most at the horizontal and
  vertical acceleration limits, and the command point moves with it;
* acceleration alone: the commanded velocity changes at that acceleration;
* position with velocity (and acceleration): a point that starts where it was sent and moves at
  that velocity, given to the controller with the velocity and acceleration as feed-forward.

A velocity or acceleration target older than GUID_TIMEOUT is ArduCopter's lost stream: the
targets become zero, the vehicle brakes at the acceleration limits and holds where it stops
(a position target stays where it got to). NED metres, m/s, m/s², simulated seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

LEASH = 2.0  # m: the command point never runs further than this ahead of the vehicle


@dataclass
class GuidedTarget:
    """One accepted target (None: that part was masked out)."""

    t: float  # s, simulated time of arrival
    position: np.ndarray | None = None  # m NED
    velocity: np.ndarray | None = None  # m/s NED
    accel: np.ndarray | None = None  # m/s² NED
    _point: np.ndarray | None = field(default=None, repr=False)  # the command point, m NED
    _vel: np.ndarray = field(default_factory=lambda: np.zeros(3), repr=False)  # m/s

    def start(self, position: np.ndarray, velocity: np.ndarray) -> None:
        """Begin from the vehicle's state (m NED, m/s NED): the shaped command starts there."""
        self._point = np.array(position, dtype=float)
        self._vel = np.array(velocity, dtype=float)

    def step(self, t: float, dt: float, pos: np.ndarray, timeout: float,
             acc_xy: float, acc_z: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """(target m NED, velocity feed-forward m/s, acceleration feed-forward m/s²) at ``t``."""
        stale = t - self.t > timeout
        age = min(t - self.t, timeout)
        if self.position is not None:  # position + velocity (+ acceleration)
            vel = np.zeros(3) if self.velocity is None or stale else self.velocity
            acc = np.zeros(3) if self.accel is None or stale else self.accel
            if self.velocity is not None:
                point = self.position + self.velocity * age
            else:
                point = self.position
            return point, vel, acc
        if self._point is None:
            self.start(pos, np.zeros(3))
        if self.velocity is not None:
            goal = self.velocity + (0.0 if self.accel is None else self.accel * age)
            if stale:
                goal = np.zeros(3)
            new_vel = _towards(self._vel, goal, acc_xy * dt, acc_z * dt)
        elif stale:  # acceleration alone, lost: brake
            new_vel = _towards(self._vel, np.zeros(3), acc_xy * dt, acc_z * dt)
        else:  # acceleration alone
            new_vel = self._vel + self.accel * dt
        acc_ff = (new_vel - self._vel) / dt
        self._vel = new_vel
        self._point = self._point + new_vel * dt
        lag = self._point - np.asarray(pos, dtype=float)
        dist = float(np.linalg.norm(lag))
        if dist > LEASH:  # the vehicle cannot keep up (a wall, the tilt limit): wait for it
            self._point = np.asarray(pos, dtype=float) + lag * (LEASH / dist)
        return self._point.copy(), new_vel.copy(), acc_ff


def _towards(v: np.ndarray, goal: np.ndarray, dv_xy: float, dv_z: float) -> np.ndarray:
    """``v`` moved towards ``goal`` by at most ``dv_xy`` horizontally and ``dv_z`` vertically."""
    out = np.array(v, dtype=float)
    d = goal[:2] - v[:2]
    n = math.hypot(d[0], d[1])
    out[:2] = goal[:2] if n <= dv_xy else v[:2] + d * (dv_xy / n)
    dz = goal[2] - v[2]
    out[2] = goal[2] if abs(dz) <= dv_z else v[2] + math.copysign(dv_z, dz)
    return out
