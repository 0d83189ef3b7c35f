"""Collision Characterization (thesis §5.3): four response indicators → fuzzy logic → CRI.

Indicators (§5.3.1), with ê_N from Collision Identification and t_D its detection time:

1. pre-collision inclination ζ by (3.1), e_T = e_Z × ê_N by (2.9), e_z^I = q̂ ⊙ (−e_z) by (3.2),
   with the q̂ of ``q_samples_before`` (2) samples before t_D; available at t_D;
2. ‖[ã_x, ã_y]‖ of the raw body-frame accelerometer, in g, at t_D + 8 ms;
3. the flipping direction angle η = ∠(ê_N, (q̂ ⊙ ω̂) × e_Z) by (5.5), at t_D + 8 ms
   (η > 90°: flipping toward the wall (5.6)); with no horizontal flipping motion at all the angle
   is undefined and is taken as 90°, "sideways";
4. ‖[p̂, q̂]‖ of the gyro, in rad/s, at t_D + 12 ms.

Each is taken at the first sample at or after its time: at 200 Hz, 10 ms and 15 ms after t_D
(the thesis's PX4 loop ran at 250 Hz). The Mamdani system of §5.3.3 (``crp_onboard.fuzzy``,
rule sets of Table 5–1, sets in params/pipeline.toml) turns them into the CRI in [−1, 1].
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from crp_onboard import topics
from crp_onboard.bus import Bus
from crp_onboard.frames import UP, G, cross, rotate
from crp_onboard.messages import Characterized, CollisionDetected, Indicators, Sample
from crp_onboard.params import CharacterizationParams


def inclination_deg(q, e_n) -> float:
    """ζ (deg) by (3.1): positive when the thrust axis leans into the wall (against e_N)."""
    e_z_i = rotate(q, (0.0, 0.0, -1.0))  # (3.2): the body's up axis in NED
    e_t = cross(UP, e_n)  # (2.9)
    n_t = math.hypot(*e_t)
    if n_t < 1e-12:
        raise ValueError("the wall normal must be horizontal")
    e_t = e_t / n_t
    w = e_z_i - (e_z_i @ e_t) * e_t  # projection on the vertical plane normal to the wall
    n = math.hypot(*w)
    if n < 1e-12:  # thrust axis along the wall: the projection vanishes
        return 90.0
    angle = math.degrees(math.acos(max(-1.0, min(1.0, float(w @ UP) / n))))
    return angle if float(w @ -np.asarray(e_n)) >= 0.0 else -angle


def flip_angle_deg(q, gyro, e_n) -> float:
    """η (deg) by (5.5): angle between ê_N and the horizontal direction the top is flipping to."""
    flip = cross(rotate(q, gyro), UP)  # (q̂ ⊙ ω̂) × e_Z, horizontal
    n = math.hypot(*flip)
    if n < 1e-9:
        return 90.0
    return math.degrees(math.acos(max(-1.0, min(1.0, float(np.asarray(e_n) @ flip) / n))))


class CollisionCharacterization:
    """Subscribes to ``sample`` and ``collision_detected``; publishes ``characterized``."""

    def __init__(self, bus: Bus, params: CharacterizationParams, fuzzy):
        self.bus = bus
        self.p = params
        self.fuzzy = fuzzy  # anything with evaluate((ζ°, g, η°, rad/s)) -> CRI
        self._q_history: deque[np.ndarray] = deque(maxlen=params.q_samples_before + 1)
        self._pending: CollisionDetected | None = None
        self._values: dict[int, tuple[float, int]] = {}
        bus.subscribe(topics.COLLISION_DETECTED, self.on_detected)
        bus.subscribe(topics.SAMPLE, self.on_sample)

    def on_detected(self, d: CollisionDetected) -> None:
        # The sample at t_D has already been appended to the history (nodes see "sample"
        # before the "collision_detected" it causes), so the oldest entry is q̂ from
        # q_samples_before samples before t_D, or the oldest available early in a flight.
        q_before = self._q_history[0]
        self._pending = d
        self._values = {1: (inclination_deg(q_before, d.wall_normal), d.time_usec)}

    def on_sample(self, s: Sample) -> None:
        self._q_history.append(s.q)
        d = self._pending
        if d is None:
            return
        since = s.time_usec - d.time_usec
        if 2 not in self._values and since >= self.p.accel_time_us:
            self._values[2] = (math.hypot(s.accel[0], s.accel[1]) / G, s.time_usec)
        if 3 not in self._values and since >= self.p.flip_time_us:
            self._values[3] = (flip_angle_deg(s.q, s.gyro, d.wall_normal), s.time_usec)
        if 4 not in self._values and since >= self.p.omega_time_us:
            self._values[4] = (math.hypot(s.gyro[0], s.gyro[1]), s.time_usec)
        if len(self._values) == 4:
            v = self._values
            ind = Indicators(v[1][0], v[2][0], v[3][0], v[4][0],
                             (v[1][1], v[2][1], v[3][1], v[4][1]))  # fmt: skip
            cri = float(self.fuzzy.evaluate(ind.as_tuple()))
            self._pending = None
            self.bus.publish(topics.CHARACTERIZED, Characterized(s.time_usec, cri, ind))
