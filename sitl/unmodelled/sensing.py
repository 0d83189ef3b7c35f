"""Sensing and estimation effects: what the IMU and the attitude estimate get wrong."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from sitl.effects import Effect, Snapshot
from sitl.rotations import quat_from_euler, quat_multiply, rotation_matrix
from sitl.sensors.imu import ImuSample


class ImuMisalignment(Effect):
    """The IMU is mounted rotated by (roll, pitch) rad from the body axes: both sensors read the
    body-frame vectors rotated into the sensor frame (a mounting error of a few degrees)."""

    def __init__(self, roll: float, pitch: float):
        limit = math.radians(10.0)
        if not (abs(roll) <= limit and abs(pitch) <= limit):
            raise ValueError(f"misalignment must be within ±10°, got {roll}, {pitch} rad")
        # sensor ← body: the transpose of the mounting rotation body ← sensor
        self.r = rotation_matrix(quat_from_euler(roll, pitch, 0.0)).T

    def imu(self, snap: Snapshot, sample, rng):
        return ImuSample(sample.t, self.r @ sample.accel, self.r @ sample.gyro)


class ImuLatency(Effect):
    """The IMU's samples arrive ``latency`` seconds late (filter group delay, bus), stamped as
    current: a FIFO at the sample rate, so the delay is rounded to whole ``step`` seconds."""

    def __init__(self, latency: float, step: float = 0.005):
        if not 0.0 <= latency <= 0.1:
            raise ValueError(f"latency must be within [0, 0.1] s, got {latency}")
        self.delay = round(latency / step)
        self._queue: deque[ImuSample] = deque()

    def imu(self, snap: Snapshot, sample, rng):
        if self.delay == 0:
            return sample
        if not self._queue:
            self._queue.extend([sample] * self.delay)
        self._queue.append(sample)
        old = self._queue.popleft()
        return ImuSample(sample.t, old.accel, old.gyro)


class AttitudeEstimateError(Effect):
    """The autopilot's attitude estimate lags the truth by a first-order filter of time
    constant ``lag`` (s) and is off in heading by ``heading_error`` (rad): what ATTITUDE and
    ATTITUDE_QUATERNION report (and the companion computes with). Rates are unchanged."""

    def __init__(self, lag: float, heading_error: float, step: float = 0.005):
        if not 0.0 <= lag <= 0.5:
            raise ValueError(f"lag must be within [0, 0.5] s, got {lag}")
        if not abs(heading_error) <= math.pi:
            raise ValueError(f"heading_error must be within ±π rad, got {heading_error}")
        self.alpha = step / (lag + step)
        self.offset = quat_from_euler(0.0, 0.0, heading_error)
        self._q: np.ndarray | None = None

    def estimate(self, snap: Snapshot, q: np.ndarray, rates: np.ndarray):
        if self._q is None:
            self._q = np.array(q, dtype=float)
        else:
            if self._q @ q < 0.0:
                q = -q
            self._q = self._q + self.alpha * (q - self._q)  # normalized lerp: small steps
            self._q /= np.linalg.norm(self._q)
        return quat_multiply(self.offset, self._q), rates
