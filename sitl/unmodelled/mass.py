"""Mass properties the vehicle file gets wrong: the centre of mass, the mass, the inertia."""

from __future__ import annotations

import numpy as np

from sitl.effects import Effect, Snapshot
from sitl.rotations import cross3
from sitl.sensors.imu import ImuSample


class MassProperties(Effect):
    """The vehicle's true centre of mass sits ``cm_offset`` (FRD, m) from where the vehicle file
    puts it, its mass is ``mass_scale`` times and its inertia ``inertia_scale`` times the
    file's.

    A ``plant`` change (the physics flies the true values; the autopilot's mixer and hover
    thrust keep the file's): every body-fixed point the kernel knows relative to the CM, the
    rotor hubs r_Tj and the bumper centres r_Bj, moves by −d. The inertia about the true CM is
    the file's, scaled, plus the parallel-axis term m (|d|² I − d dᵀ) of the shift (the file's
    inertia is about the file's CM). The IMU sits at r_S − d from the true CM: the ``imu`` hook
    adds the lever-arm change of (5.7), ω̇ × (−d) + ω × (ω × (−d)), which needs the angular
    acceleration of the snapshot.
    """

    def __init__(self, cm_offset=(0.0, 0.0, 0.0), mass_scale: float = 1.0,
                 inertia_scale: float = 1.0):  # fmt: skip
        d = np.asarray(cm_offset, dtype=float)
        if d.shape != (3,) or not np.all(np.abs(d) <= 0.1):
            raise ValueError(f"cm_offset must be 3 numbers within ±0.1 m, got {cm_offset}")
        if not (0.5 <= mass_scale <= 2.0 and 0.3 <= inertia_scale <= 3.0):
            raise ValueError(
                f"mass_scale must be within [0.5, 2] and inertia_scale within [0.3, 3], got "
                f"{mass_scale}, {inertia_scale}"
            )
        self.d = d
        self.mass_scale, self.inertia_scale = float(mass_scale), float(inertia_scale)

    def plant(self, model):
        mass = model.mass * self.mass_scale
        d = self.d
        inertia = model.inertia * self.inertia_scale + mass * (d @ d * np.eye(3) - np.outer(d, d))
        return model._replace(
            mass=mass,
            inertia=np.ascontiguousarray(inertia),
            inertia_inv=np.ascontiguousarray(np.linalg.inv(inertia)),
            rotor_pos=np.ascontiguousarray(model.rotor_pos - d),
            bumper_centre=np.ascontiguousarray(model.bumper_centre - d),
        )

    def imu(self, snap: Snapshot, sample, rng):
        if not self.d.any() or snap.angular_acceleration is None:
            return sample
        w, r = snap.body_rates, -self.d
        lever = cross3(snap.angular_acceleration, r) + cross3(w, cross3(w, r))
        return ImuSample(sample.t, sample.accel + lever, sample.gyro)
