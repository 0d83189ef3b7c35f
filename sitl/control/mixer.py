"""Mixer: collective thrust and body moments to rotor speeds (PX4's control allocation role).

Each rotor j gives thrust f_j = k_t Ω_j² along body −z at r_Tj, so (FRD)
``T = Σ f_j``, ``M_x = −Σ y_j f_j``, ``M_y = Σ x_j f_j`` and, from the reaction torque of
sitl.physics.dynamics, ``M_z = −Σ s_j (k_d/k_t) f_j``. The mixer inverts that 4×4 map.
On saturation, yaw is given up first (as PX4 does): the largest share of the yaw moment that
keeps every rotor within its limits is kept, then rotor thrusts are clipped.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.vehicle import Vehicle


def allocation_matrix(vehicle: Vehicle) -> np.ndarray:
    """Rotor thrusts (N) to (collective N, roll, pitch, yaw moment N·m, FRD): the quadrotor's
    geometry (rotor positions, spin directions) and k_d / k_t."""
    x, y = vehicle.rotor_pos[:, 0], vehicle.rotor_pos[:, 1]
    return np.vstack([np.ones(4), -y, x, -vehicle.rotor_spin * vehicle.k_d / vehicle.k_t])


class Mixer:
    def __init__(self, vehicle: Vehicle):
        self.allocation = allocation_matrix(vehicle)
        self.inverse = np.linalg.inv(self.allocation)
        self._rows = tuple(tuple(r) for r in self.inverse.tolist())
        self._yaw_column = self.inverse[:, 3].tolist()
        self.k_t = vehicle.k_t
        self.f_min = vehicle.k_t * vehicle.omega_min**2
        self.f_max = vehicle.k_t * vehicle.omega_max**2

    def rotor_speeds(self, thrust: float, moment) -> np.ndarray:
        """Rotor speed commands (rad/s) for collective thrust (N) and body moment (N·m, FRD)."""
        # Four numbers: Python floats cost a fraction of numpy's per-call overhead, and give
        # the same values (the same IEEE operations in the same order).
        t, m_x, m_y, m_z = float(thrust), float(moment[0]), float(moment[1]), float(moment[2])
        # P [T, M_x, M_y, 0] as numpy's matrix-vector product adds it, (a + c) + (b + d)
        f_base = [(a * t + c * m_y) + (b * m_x + d * 0.0) for a, b, c, d in self._rows]
        f_yaw = [c * m_z for c in self._yaw_column]
        f = [fb + fy for fb, fy in zip(f_base, f_yaw, strict=True)]
        lo, hi = self.f_min, self.f_max
        if min(f) < lo or max(f) > hi:
            share = 1.0
            for fb, fy in zip(f_base, f_yaw, strict=True):
                if fy > 0.0 and fb + fy > hi:
                    share = min(share, max(0.0, (hi - fb) / fy))
                elif fy < 0.0 and fb + fy < lo:
                    share = min(share, max(0.0, (lo - fb) / fy))
            f = [min(max(fb + share * fy, lo), hi) for fb, fy in zip(f_base, f_yaw, strict=True)]
        k_t = self.k_t
        return np.array([math.sqrt(x / k_t) for x in f])
