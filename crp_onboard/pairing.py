"""Pairing the autopilot's IMU and attitude streams into pipeline samples, by time stamp.

HIGHRES_IMU (µs) and the attitude estimate (ATTITUDE_QUATERNION, preferred, or ATTITUDE; both
ms) arrive as separate messages. Each IMU sample is paired with the newest attitude whose time
is within ``tolerance_us`` after it or any time before it: it is released as soon as an attitude
at least as new has arrived (PX4 SITL and crp's SITL send both of a sample together), or, if the
attitude stream lags, when the next IMU sample arrives, with the newest attitude then known.
Once an ATTITUDE_QUATERNION has been seen, ATTITUDE is ignored: Euler angles are singular at
±90° pitch, which a flipping vehicle passes through. With ``max_age_us``, an IMU sample whose
newest attitude is older than that (the attitude stream lags or stopped) is dropped and counted
in :attr:`Pairer.stale`: (5.1) with a stale q̂ rotates the specific force wrongly.
"""

from __future__ import annotations

import math

import numpy as np

from crp_onboard.frames import from_euler
from crp_onboard.messages import Sample


class Pairer:
    """Feed :meth:`imu` and :meth:`attitude`; each returns the samples now complete."""

    def __init__(self, tolerance_us: int = 1000, max_age_us: int | None = None):
        self.tolerance_us = tolerance_us  # ATTITUDE's time stamp has 1 ms resolution
        self.max_age_us = max_age_us  # None: any attitude before the sample will do
        self.quaternion_seen = False
        self._att_time = -1  # µs
        self._q: np.ndarray | None = None
        self._pending: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.unpaired = 0  # IMU samples dropped because no attitude had arrived yet
        self.stale = 0  # IMU samples dropped because the newest attitude was too old

    def imu(self, time_usec: int, accel, gyro) -> list[Sample]:
        """A HIGHRES_IMU: specific force (m/s², FRD) and rates (rad/s, FRD)."""
        out = []
        if self._q is None:  # no attitude yet: nothing to pair with, keep only the newest
            self.unpaired += len(self._pending)
            self._pending.clear()
        elif self._pending:  # a newer IMU sample: the older ones wait no longer
            out = self._release(len(self._pending))
        self._pending.append((time_usec, np.asarray(accel, float), np.asarray(gyro, float)))
        if self._q is not None and self._att_time >= time_usec - self.tolerance_us:
            out += self._release(len(self._pending))
        return out

    def attitude_quaternion(self, time_boot_ms: int, q) -> list[Sample]:
        self.quaternion_seen = True
        return self._attitude(time_boot_ms * 1000, q)

    def attitude_euler(self, time_boot_ms: int, roll: float, pitch: float, yaw: float):
        if self.quaternion_seen:
            return []
        return self._attitude(time_boot_ms * 1000, from_euler(roll, pitch, yaw))

    def _attitude(self, time_usec: int, q) -> list[Sample]:
        w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else map(float, q)
        n = math.sqrt(w * w + x * x + y * y + z * z)
        if not (math.isfinite(n) and n > 0.5):
            return []  # not an attitude: never let it reach the nodes
        self._att_time, self._q = time_usec, np.array((w / n, x / n, y / n, z / n))
        pending, newest = self._pending, time_usec + self.tolerance_us
        if len(pending) == 1:  # the usual case: one IMU sample waiting for its attitude
            return self._release(1 if pending[0][0] <= newest else 0)
        return self._release(sum(1 for t, _, _ in pending if t <= newest))

    def _release(self, n: int) -> list[Sample]:
        if self._q is None or n == 0:
            return []
        done, self._pending = self._pending[:n], self._pending[n:]
        q, att, age = self._q, self._att_time, self.max_age_us
        if age is not None and (done[0][0] - att > age if n == 1 else
                                any(t - att > age for t, _, _ in done)):  # fmt: skip
            kept = [d for d in done if d[0] - att <= age]
            self.stale += len(done) - len(kept)
            done = kept
        return [Sample(t, a, g, q) for t, a, g in done]
