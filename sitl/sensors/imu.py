"""IMU model: accelerometer at r_S by (5.7)–(5.8), gyroscope with noise and bias.

The accelerometer measures the specific force at its own position r_S (FRD, from the CM):

    a_S   = a + Ω̇ × (q ⊙ r_S) + Ω × (Ω × (q ⊙ r_S))          (5.7), NED
    a_acc = q⁻¹ ⊙ (a_S − g)                                   (5.8), FRD

with a the CM acceleration, Ω = q ⊙ ω and Ω̇ = q ⊙ ω̇ (d/dt of R ω is R(ω̇ + ω × ω) = R ω̇),
and g = (0, 0, +g) in NED, so a vehicle at rest reads −g on its z axis, as PX4's sensor_accel
does.
Noise is zero-mean Gaussian with the covariance Q_acc of §5.2; the gyroscope reads ω plus a
constant bias plus white noise. ``noise=False`` gives the thesis's perfect sensing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl.rotations import cross3, quat_rotate_inv
from sitl.simulator import Simulator
from sitl.vehicle import ImuParams


@dataclass(frozen=True)
class ImuSample:
    """One IMU sample: time (s), specific force (m/s², FRD), angular rate (rad/s, FRD)."""

    t: float
    accel: np.ndarray
    gyro: np.ndarray


class Imu:
    """Samples the IMU of a simulated vehicle; every random draw comes from ``seed``."""

    def __init__(self, params: ImuParams, seed: int | None = 0, noise: bool = True):
        self.params = params
        self.noise = noise
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._chol = np.linalg.cholesky(params.accel_covariance)

    def true_specific_force(self, sim: Simulator) -> np.ndarray:
        """Noise-free accelerometer reading (m/s², FRD) by (5.7)–(5.8).

        Evaluated in body axes: q⁻¹ ⊙ (a × b) = (q⁻¹ ⊙ a) × (q⁻¹ ⊙ b), so (5.8) applied to
        (5.7) is  a_acc = (v̇ + ω × v) + ω̇ × r_S + ω × (ω × r_S) − q⁻¹ ⊙ g  with v, ω the body
        velocity and rate (v̇ + ω × v is the CM's inertial acceleration in body axes); the same
        value with one rotation instead of four.
        """
        y = sim.y
        dy = sim.state_derivative()
        w, r_s = y[10:13], self.params.position
        a_cm = dy[3:6] + cross3(w, y[3:6])
        a_s = a_cm + cross3(dy[10:13], r_s) + cross3(w, cross3(w, r_s))  # (5.7), body axes
        return a_s - quat_rotate_inv(y[6:10], (0.0, 0.0, sim.model.gravity))  # (5.8)

    def sample(self, sim: Simulator, specific_force: np.ndarray | None = None) -> ImuSample:
        """Sample now, then pass the sample through the simulator's effects' ``imu`` hooks.

        ``specific_force``, if given, is :meth:`true_specific_force` of this same state (for
        many samples of a state that does not change: see :meth:`samples_at_rest`)."""
        accel = self.true_specific_force(sim) if specific_force is None else specific_force.copy()
        gyro = sim.y[10:13].copy()
        if self.noise:
            accel = accel + self._chol @ self.rng.standard_normal(3)
            gyro = (
                gyro
                + self.params.gyro_bias
                + self.params.gyro_noise_std * self.rng.standard_normal(3)
            )
        sample = ImuSample(t=sim.t, accel=accel, gyro=gyro)
        if sim.effects:
            snap = sim.snapshot()
            for eff in sim.effects:
                sample = eff.imu(snap, sample, self.rng)
        return sample

    def samples_at_rest(self, sim: Simulator, n: int) -> list[ImuSample]:
        """``n`` samples of the simulator's present state, which stays as it is (each with its
        own noise draws, in the order ``n`` calls of :meth:`sample` make them): the noise-free
        reading is computed once."""
        force = self.true_specific_force(sim)
        if sim.effects or not self.noise:  # an effect's imu hook may draw from the rng too
            return [self.sample(sim, force) for _ in range(n)]
        # all the draws at once: the generator gives the same numbers in the same order as
        # n calls of sample() (accelerometer three, then gyroscope three, per sample)
        z = self.rng.standard_normal((n, 2, 3))
        gyro = sim.y[10:13].copy()
        bias, std, chol, t = self.params.gyro_bias, self.params.gyro_noise_std, self._chol, sim.t
        return [ImuSample(t=t, accel=force + chol @ z[i, 0], gyro=gyro + bias + std * z[i, 1])
                for i in range(n)]  # fmt: skip
