"""Propulsion effects: rotors near or touching the wall, and late rotor commands."""

from __future__ import annotations

from collections import deque

import numpy as np

from sitl.effects import Effect, Snapshot
from sitl.rotations import quat_rotate


class ContactThrustLoss(Effect):
    """Rotors whose bumper touches a wall lose a fraction of their thrust while it touches.

    §4.2.3: on intense first contacts Navi's propellers touched the bumper or the wall, which
    "would undoubtedly slow its rotation". Modelled as a thrust gain ``1 − fraction`` on k_t Ω²
    of rotor j while bumper j is in contact with any wall.
    """

    def __init__(self, fraction: float):
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"fraction must be within [0, 1], got {fraction}")
        self.fraction = float(fraction)

    def thrust_gain(self, snap: Snapshot):
        touching = snap.in_contact.any(axis=1)
        if not touching.any():
            return None
        return np.where(touching, 1.0 - self.fraction, 1.0)


class WallEffect(Effect):
    """Thrust of a rotor near a wall, like the ground effect turned sideways (§6.2).

    Rotor j's thrust gain is ``1 + coefficient · (R / d_j)²`` with d_j the distance (m) from its
    hub to the nearest wall, floored at R, and R the bumper radius (the propeller's size scale):
    the gain is ``1 + coefficient`` with the bumper touching and fades as 1/d². The coefficient
    is dimensionless; a ground effect at one radius gives about +0.07.
    """

    def __init__(self, coefficient: float, rotor_positions, radius: float, walls):
        if not -0.5 <= coefficient <= 0.5:
            raise ValueError(f"coefficient must be within [-0.5, 0.5], got {coefficient}")
        self.coefficient = float(coefficient)
        self.rotors = np.asarray(rotor_positions, dtype=float)  # (4, 3) FRD, m
        self.radius = float(radius)
        self.normals = np.array([w.normal for w in walls], dtype=float)  # (n, 3) NED
        self.offsets = np.array([w.offset for w in walls], dtype=float)

    def thrust_gain(self, snap: Snapshot):
        hubs = snap.position + np.array([quat_rotate(snap.quaternion, r) for r in self.rotors])
        d = (hubs @ self.normals.T - self.offsets).min(axis=1)  # (4,) m, nearest wall
        d = np.maximum(d, self.radius)
        return 1.0 + self.coefficient * (self.radius / d) ** 2


class ActuatorLatency(Effect):
    """Rotor commands reach the motors ``latency`` seconds late (ESC protocol, PWM period).

    A FIFO of the commands at the simulator's step rate (200 Hz in a SITL flight), so the delay
    is a whole number of steps: latency is rounded to the nearest ``step`` seconds.
    """

    def __init__(self, latency: float, step: float = 0.005):
        if not 0.0 <= latency <= 0.2:
            raise ValueError(f"latency must be within [0, 0.2] s, got {latency}")
        self.delay = round(latency / step)
        self._queue: deque[np.ndarray] = deque()

    def motor_command(self, snap: Snapshot, cmd: np.ndarray) -> np.ndarray:
        if self.delay == 0:
            return cmd
        if not self._queue:  # the motors spun at the current speed before the record began
            self._queue.extend([snap.rotor_speeds.copy()] * self.delay)
        self._queue.append(np.array(cmd, dtype=float))
        return self._queue.popleft()
