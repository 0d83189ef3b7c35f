"""The autopilot's state estimate from noisy sensing, as PX4 flies on EKF2's output.

Two small filters at the 200 Hz sample rate, in NED/FRD and SI:

* **Attitude**: a nonlinear complementary filter on SO(3) (Mahony, Hamel & Pflimlin 2008) on the
  gyroscope and accelerometer of :mod:`sitl.sensors.imu`, with the heading from motion capture
  (the thesis's lab gives pose; outdoors it would be the magnetometer). The gyroscope is
  integrated, q̇ = ½ q ⊗ (0, ω − b̂ + k_P e); the correction e is the cross product of the
  measured and predicted "down" directions in body axes (the accelerometer reads −g along body
  z at rest) plus the heading error about NED z, and the gyro bias follows ḃ = −k_I e. The
  accelerometer is trusted only while its magnitude is within ``accel_gate`` of g (a collision
  or a hard manoeuvre is not gravity).
* **Position and velocity**: per NED axis a Kalman filter on (p, v) whose input is the
  accelerometer rotated to NED plus gravity, a = R(q̂) f + (0, 0, g), corrected by the motion
  capture position p_m = p + N(0, σ_p²) at every sample.

The rates the controllers use are the gyroscope's, less the estimated bias (PX4's rate loop
also runs on the raw gyro). Every random draw comes from the seed given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.paramfile import PARAMS_DIR, Field, load_toml
from sitl.rotations import cross3, euler_from_quat, quat_multiply, quat_rotate, quat_rotate_inv

SCHEMA = {  # what each one is: params/estimator.toml
    "tilt_gain": Field("float", low=0.0, high=50.0, unit="rad/s"),
    "yaw_gain": Field("float", low=0.0, high=50.0, unit="rad/s"),
    "bias_gain": Field("float", low=0.0, high=10.0, unit="rad/s²"),
    "accel_gate": Field("float", low=0.0, high=1.0, unit="fraction of g"),
    "position_std": Field("float", low=0.0, high=10.0, unit="m"),
    "yaw_std": Field("float", low=0.0, high=1.0, unit="rad"),
    "accel_std": Field("float", low=0.01, high=100.0, unit="m/s²"),
}


GATE = 5.0  # σ: the innovation gate of the ratios reported (EKF2's default position gate)


@dataclass(frozen=True)
class EstimatorParams:
    tilt_gain: float = 0.02
    yaw_gain: float = 0.5
    bias_gain: float = 0.0005
    accel_gate: float = 0.1
    position_std: float = 0.002
    yaw_std: float = 0.002
    accel_std: float = 1.5


def load_estimator_params(path=None) -> EstimatorParams:
    """``params/estimator.toml`` (or ``path``), validated."""
    d = load_toml(path or PARAMS_DIR / "estimator.toml", SCHEMA)
    return EstimatorParams(**d)


class Estimator:
    """Attitude, position and velocity from one IMU sample and one position fix per sample."""

    def __init__(
        self,
        params: EstimatorParams,
        gravity: float,
        dt: float,
        seed: int | None = 0,
        noise: bool = True,
    ):
        self.p = params
        # False: motion capture measures the pose exactly (the SITL's perfect sensing: the
        # filter then runs on the IMU's deterministic errors alone, such as an effect's latency)
        self.noise = noise
        self.g = gravity
        self.dt = dt
        # a stream of its own: the IMU's draws are unchanged whether the estimator runs or not
        self.rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.bias = np.zeros(3)
        self.rates = np.zeros(3)
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self._cov = np.array([[self.p.position_std**2 + 1e-6, 0.0], [0.0, 1.0]])  # per axis
        self._fresh = False  # True between reset() and the first update()
        self._steady_chol: np.ndarray | None = None  # Cholesky factor of the steady covariance
        # innovation test ratios as EKF2 reports them (innovation² / (gate² · its variance),
        # gate 5σ; under 1 passes), for ESTIMATOR_STATUS
        self.pos_horiz_ratio = 0.0
        self.pos_vert_ratio = 0.0
        self.yaw_ratio = 0.0

    def reset(self, position, velocity, q) -> None:
        """Start from a known state (the vehicle at rest where it boots, or a scenario's),
        given at the sample whose measurements the next :meth:`update` brings.

        The filter starts as if it had been running: its position/velocity covariance is the
        steady state of its own recursion, not the boot-time (1 m/s)² velocity uncertainty
        that would let the first position fixes' noise, and the first sample's prediction,
        pull the velocity by metres per second (a scenario starting in flight, 0.25 s before a
        collision, would otherwise fly its approach on a transient)."""
        self.position = np.array(position, dtype=float)
        self.velocity = np.array(velocity, dtype=float)
        self.q = np.array(q, dtype=float) / np.linalg.norm(q)
        self.bias = np.zeros(3)
        self._cov = self._steady_covariance()
        self._fresh = True

    def _steady_covariance(self) -> np.ndarray:
        """The (p, v) covariance the per-axis Kalman filter converges to (its Riccati
        recursion iterated to a fixed point), m² and (m/s)²."""
        dt, p = self.dt, self.p
        f = np.array([[1.0, dt], [0.0, 1.0]])
        gq = np.array([0.5 * dt * dt, dt])
        r = max(p.position_std, 1e-6) ** 2
        cov = np.array([[r + 1e-6, 0.0], [0.0, 1.0]])
        for _ in range(20000):
            pred = f @ cov @ f.T + np.outer(gq, gq) * p.accel_std**2
            gain = pred[:, 0] / (pred[0, 0] + r)
            new = pred - np.outer(gain, pred[0, :])
            if np.allclose(new, cov, rtol=1e-9, atol=0.0):
                return new
            cov = new
        return cov

    def steady_error(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """A draw of the filter's settled position and velocity error (m, m/s NED, estimate −
        truth), per axis from its steady (p, v) covariance (the two are correlated): what the
        estimate of a vehicle that has flown a while is off by."""
        if self._steady_chol is None:
            self._steady_chol = np.linalg.cholesky(self._steady_covariance())
        e = self._steady_chol @ rng.standard_normal((2, 3))
        return e[0], e[1]

    def show_rates(self, gyro) -> None:
        """The rates (rad/s FRD) of a gyro reading, less the bias, without filtering it: what
        the estimate reports at the sample :meth:`reset` gave the state at."""
        self.rates = np.asarray(gyro, dtype=float) - self.bias

    def update(self, gyro, accel, true_position, true_yaw: float) -> None:
        """One sample: IMU reading (rad/s, m/s² FRD) and the pose motion capture would see."""
        p, dt = self.p, self.dt
        if self._fresh:
            # the sample :meth:`reset` gave the state at: nothing to predict or correct yet
            self._fresh = False
            self.show_rates(gyro)
            return
        # ----- attitude
        e_tilt = np.zeros(3)
        norm = float(np.linalg.norm(accel))
        if norm > 0.0 and abs(norm - self.g) < p.accel_gate * self.g:
            measured_down = -np.asarray(accel) / norm
            predicted_down = quat_rotate_inv(self.q, (0.0, 0.0, 1.0))
            e_tilt = cross3(measured_down, predicted_down)
        yaw_m = true_yaw + (p.yaw_std * self.rng.standard_normal() if self.noise else 0.0)
        d_yaw = (yaw_m - euler_from_quat(self.q)[2] + math.pi) % (2.0 * math.pi) - math.pi
        e_yaw = quat_rotate_inv(self.q, (0.0, 0.0, d_yaw))
        self.yaw_ratio = d_yaw**2 / (GATE**2 * max(p.yaw_std, 1e-6) ** 2)
        self.bias -= p.bias_gain * (e_tilt + e_yaw) * dt
        self.rates = np.asarray(gyro, dtype=float) - self.bias
        w = self.rates + p.tilt_gain * e_tilt + p.yaw_gain * e_yaw
        angle = float(np.linalg.norm(w)) * dt
        if angle > 0.0:
            axis = w / np.linalg.norm(w)
            dq = np.concatenate([[math.cos(angle / 2.0)], axis * math.sin(angle / 2.0)])
            self.q = quat_multiply(self.q, dq)
            self.q /= np.linalg.norm(self.q)
        # ----- position and velocity, per axis: x = (p, v), input a, measurement p
        a = quat_rotate(self.q, accel) + np.array([0.0, 0.0, self.g])
        self.position = self.position + self.velocity * dt + 0.5 * a * dt * dt
        self.velocity = self.velocity + a * dt
        f = np.array([[1.0, dt], [0.0, 1.0]])
        gq = np.array([0.5 * dt * dt, dt])
        cov = f @ self._cov @ f.T + np.outer(gq, gq) * p.accel_std**2
        r = max(p.position_std, 1e-6) ** 2
        gain = cov[:, 0] / (cov[0, 0] + r)
        measured = np.asarray(true_position, dtype=float)
        if self.noise:
            measured = measured + p.position_std * self.rng.standard_normal(3)
        innovation = measured - self.position
        ratio = innovation**2 / (GATE**2 * (cov[0, 0] + r))
        self.pos_horiz_ratio, self.pos_vert_ratio = float(max(ratio[0], ratio[1])), float(ratio[2])
        self.position = self.position + gain[0] * innovation
        self.velocity = self.velocity + gain[1] * innovation
        self._cov = cov - np.outer(gain, cov[0, :])

    @property
    def position_accuracy(self) -> float:
        """1σ of the position estimate (m), per axis."""
        return float(math.sqrt(self._cov[0, 0]))
