"""How far the vehicle has surely moved off the wall since a collision, from the IMU alone (ours).

Re-orientation ends a recovery with the vehicle upright; this node makes sure it also ends
*away* from the wall (at least ``away_distance`` along ê_N from where it touched), without a
position or velocity estimate. Two facts make an IMU-only lower bound possible:

* **in contact or not**: the rotors push only along body −z, so the CM's specific force in the
  body x–y plane is the wall's force (normal and friction) plus rotor drag (a few tenths of a
  m/s² at these speeds). With the IMU at r_S from the CM (FRD, m) and ω̇ by differencing the gyro::

      f_CM = ã_acc − ω̂̇ × r_S − ω̂ × (ω̂ × r_S)            body FRD, m/s²
      in contact  ⇔  ‖mean of the last 3 [f_CM,x, f_CM,y]‖ > contact_g · g

  whatever the attitude (a steady tilted vehicle has f_CM,xy = 0); the mean of three samples
  keeps the thesis's accelerometer noise (Q_acc: σ up to 2.4 m/s² a sample) from taking a free
  vehicle for one at the wall, at 10 ms of lag (which only starts the integration later);
* **leaving the wall**: when a contact ends the bumper is back at the wall's surface (the CM no
  nearer the wall than at first contact, less the bumper's compression, millimetres to a few
  centimetres) and the velocity along ê_N is ≥ 0 (the vehicle bounced off, or slid along it).

So from the end of the last contact, integrating the CM's acceleration along ê_N (the (5.4)
lever-arm-corrected (5.1), NED) twice with zero initial velocity::

      v ← v + (â' · ê_N) Δt,      x ← x + v Δt          reset to 0 at every contact

gives x ≤ the true distance moved off the wall since the contact ended (the true start velocity
is ≥ 0; the integration's error over the ≤ 0.5 s it runs is below a centimetre with the thesis's
Q_acc noise). ``away_distance`` adds the bumper's compression to the 0.10 m the recovery aims for.
"""

from __future__ import annotations

import math

import numpy as np

from crp_onboard.frames import G, cross, rotate
from crp_onboard.identification import cm_acceleration, inertial_acceleration
from crp_onboard.messages import Sample


class AwayFromWall:
    """Lower bound ``x`` (m) of the distance moved along ``e_n`` since the last wall contact."""

    def __init__(self, imu_position, contact_g: float = 0.5, rebound: float = 0.0):
        self.r_s = np.asarray(imu_position, dtype=float)  # m, FRD from the CM
        self.contact = contact_g * G  # m/s²
        self.rebound = rebound  # share of the velocity gained after the peak kept at the end
        self._peak = -math.inf  # m/s²: the contact's largest push along e_N so far
        self._gain = 0.0  # m/s: the velocity the push gave along e_N since that peak
        self.e_n = np.array([1.0, 0.0, 0.0])
        self.x = 0.0  # m along e_N since the contact ended (a lower bound)
        self.v = 0.0  # m/s along e_N (a lower bound)
        self.in_contact = True
        self._last: Sample | None = None
        self._recent: list[np.ndarray] = []  # the last 3 f_CM,xy, m/s²

    def reset(self, s: Sample | None, e_n) -> None:
        """A collision was detected: the vehicle is at the wall, in contact."""
        self.e_n = np.asarray(e_n, dtype=float)
        self.x = self.v = 0.0
        self.in_contact = True
        self._last = s
        self._recent = []
        self._peak, self._gain = -math.inf, 0.0

    def body_force_xy(self, s: Sample, gyro_before, dt: float) -> np.ndarray:
        """[f_CM,x, f_CM,y] (m/s²): the CM's specific force across the thrust axis."""
        w = np.asarray(s.gyro, dtype=float)
        w_dot = (w - np.asarray(gyro_before, dtype=float)) / dt
        f = np.asarray(s.accel, dtype=float) - cross(w_dot, self.r_s) - cross(w, cross(w, self.r_s))
        return f[:2]

    def update(self, s: Sample) -> float:
        last = self._last
        self._last = s
        if last is None or s.time_usec <= last.time_usec or not np.all(np.isfinite(self.e_n)):
            return self.x
        dt = (s.time_usec - last.time_usec) * 1e-6
        self._recent = [*self._recent[-2:], self.body_force_xy(s, last.gyro, dt)]
        f = np.mean(self._recent, axis=0)
        a = cm_acceleration(s, inertial_acceleration(s), last.gyro, dt, self.r_s)
        a_n = float(a @ self.e_n)  # the CM's acceleration off the wall, m/s²
        if math.hypot(float(f[0]), float(f[1])) > self.contact:
            if not self.in_contact:  # back at the wall: start again from its surface
                self._peak, self._gain = -math.inf, 0.0
            self.in_contact = True
            self.x = self.v = 0.0
            # the wall's own push off it: the body x-y force in NED, along ê_N (not the
            # thrust's share, which a tilted vehicle has with or without a wall)
            f_xy = self._recent[-1]
            push = float(rotate(s.q, (f_xy[0], f_xy[1], 0.0)) @ self.e_n)
            if push > self._peak:
                self._peak, self._gain = push, 0.0
            self._gain += push * dt
            return self.x
        if self.in_contact:  # the contact is over: leaving with a share of the rebound
            self.v = self.rebound * max(self._gain, 0.0)
        self.in_contact = False
        self.v += a_n * dt
        self.x += self.v * dt
        return self.x
