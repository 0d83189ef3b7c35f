"""Sensing and estimation effects: what the IMU and the attitude estimate get wrong."""

from __future__ import annotations

import math

import numpy as np

from sitl.effects import Effect, Snapshot
from sitl.rotations import quat_from_euler, quat_multiply, rotation_matrix
from sitl.sensors.imu import ImuSample
from sitl.unmodelled.delay import FractionalDelay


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
    current: a fractional delay line at the sample rate (``sitl.unmodelled.delay``), so any
    latency is applied as given (7.5 ms is 1.5 samples at 200 Hz, not 2)."""

    def __init__(self, latency: float, step: float = 0.005):
        if not 0.0 <= latency <= 0.1:
            raise ValueError(f"latency must be within [0, 0.1] s, got {latency}")
        self.latency = float(latency)
        self._line = FractionalDelay(latency / step)

    def imu(self, snap: Snapshot, sample, rng):
        if self._line.delay == 0.0:
            return sample
        out = self._line(np.concatenate([sample.accel, sample.gyro]))
        return ImuSample(sample.t, out[:3], out[3:])


class ImuLowPass(Effect):
    """The IMU's samples pass a first-order low-pass filter of time constant ``tau`` (s) on
    every axis: an anti-aliasing or digital low-pass filter the file does not know about
    (PX4's IMU_GYRO_CUTOFF and IMU_ACCEL_CUTOFF, a MEMS part's DLPF). Exact for a signal held
    over each step: y += (1 − exp(−step/τ)) (x − y). It delays slow signals by about τ and
    also smooths: the IMU's noise and its impact spike come out lower, which a pure delay does
    not do. The cut-off is 1/(2π τ) Hz."""

    def __init__(self, tau: float, step: float = 0.005):
        if not 0.0 <= tau <= 0.1:
            raise ValueError(f"filter time constant must be within [0, 0.1] s, got {tau}")
        self.tau = float(tau)
        self.a = 1.0 - math.exp(-step / tau) if tau > 0 else 1.0
        self._y: np.ndarray | None = None

    def imu(self, snap: Snapshot, sample, rng):
        x = np.concatenate([sample.accel, sample.gyro])
        # before the first sample the signal was steady (as the delay line assumes)
        self._y = x if self._y is None else self._y + self.a * (x - self._y)
        return ImuSample(sample.t, self._y[:3].copy(), self._y[3:].copy())


class SensorError(Effect):
    """Scale-factor and bias errors of the IMU, per axis (FRD): the gyroscope reads
    ``(1 + gyro_scale) ω + gyro_bias`` and the accelerometer ``(1 + accel_scale) f +
    accel_bias``, element by element. Scales are fractions (0.02: 2 % high), biases in rad/s
    and m/s². MEMS IMUs of Navi's class are specified to ±1–3 % and 0.5 °/s, 0.5 m/s² before
    calibration."""

    def __init__(self, gyro_scale=(0.0,) * 3, gyro_bias=(0.0,) * 3,
                 accel_scale=(0.0,) * 3, accel_bias=(0.0,) * 3):  # fmt: skip
        arrays = [np.asarray(a, dtype=float) for a in (gyro_scale, gyro_bias, accel_scale,
                                                       accel_bias)]  # fmt: skip
        if any(a.shape != (3,) for a in arrays):
            raise ValueError("sensor scales and biases are 3-vectors (FRD)")
        self.gyro_scale, self.gyro_bias, self.accel_scale, self.accel_bias = arrays
        if not (np.all(np.abs(self.gyro_scale) <= 0.5) and np.all(np.abs(self.accel_scale) <= 0.5)):
            raise ValueError("scale errors must be within ±0.5 (±50 %)")

    def imu(self, snap: Snapshot, sample, rng):
        return ImuSample(
            sample.t,
            (1.0 + self.accel_scale) * sample.accel + self.accel_bias,
            (1.0 + self.gyro_scale) * sample.gyro + self.gyro_bias,
        )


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
