"""Aerodynamic effects of flying through still air (§6.2's airspeed effects)."""

from __future__ import annotations

import numpy as np

from sitl.effects import Effect, Snapshot
from sitl.rotations import quat_rotate_inv

AIR_DENSITY = 1.225  # kg/m³, ISA sea level


class RotorDrag(Effect):
    """Rotor drag and blade flapping: each rotor's in-plane force opposes the in-plane airspeed
    in proportion to its thrust, F_j = −c · T_j · v_⊥ (FRD), and acts at the rotor hub, so it
    also pitches and rolls the vehicle (the flapping moment of §6.2).

    ``coefficient`` c in s/m (N of drag per N of thrust per m/s); quadrotors of Navi's size
    measure 0.01–0.05 s/m.
    """

    def __init__(self, coefficient: float, rotor_positions, k_t: float):
        if not 0.0 <= coefficient <= 0.2:
            raise ValueError(f"coefficient must be within [0, 0.2] s/m, got {coefficient}")
        self.c = float(coefficient)
        self.rotors = np.asarray(rotor_positions, dtype=float)
        self.k_t = float(k_t)

    def wrench(self, snap: Snapshot):
        v = quat_rotate_inv(snap.quaternion, snap.velocity)  # FRD, m/s
        v_plane = np.array([v[0], v[1], 0.0])
        thrust = self.k_t * snap.rotor_speeds**2  # (4,) N
        forces = -self.c * thrust[:, None] * v_plane[None, :]  # (4, 3) FRD, N
        moment = np.cross(self.rotors, forces).sum(axis=0)
        return forces.sum(axis=0), moment


class AirframeDrag(Effect):
    """Quadratic drag of the airframe and bumpers: F = −½ ρ C_D·A |v| v at the CM, NED.

    ``cd_area`` C_D·A in m²; Navi's frame with its bumpers presents about 0.02–0.06 m².
    """

    def __init__(self, cd_area: float):
        if not 0.0 <= cd_area <= 0.5:
            raise ValueError(f"cd_area must be within [0, 0.5] m², got {cd_area}")
        self.cd_area = float(cd_area)

    def wrench(self, snap: Snapshot):
        v = snap.velocity
        f_ned = -0.5 * AIR_DENSITY * self.cd_area * np.linalg.norm(v) * v
        return quat_rotate_inv(snap.quaternion, f_ned), np.zeros(3)
