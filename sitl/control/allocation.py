"""Control allocation with sequential desaturation, in the manner of PX4's multicopter
control allocator (ControlAllocationSequentialDesaturation), for a quad-x.

Rotor thrusts f = P [T, M_x, M_y, M_z] (P the inverse of the allocation of
:class:`sitl.control.mixer.Mixer`). When some f_j would leave [f_min, f_max], the demands are
given up in PX4's order of priority:

1. roll and pitch with the collective: with ``airmode`` (PX4's MC_AIRMODE = 1) the collective
   is slid either way until the rotors fit, so the commanded roll and pitch moments are kept,
   and only if their spread alone exceeds the rotor range are they scaled down; without it the
   collective is only ever lowered, and roll and pitch are scaled down until the rotors fit;
2. yaw is added last, the largest share of it that keeps the rotors within their limits
   (after a small further slide of the collective, at most ``yaw_thrust_margin`` of the range);
3. what is still outside the limits (numerically, or with airmode off) is clipped.
"""

from __future__ import annotations

import numpy as np

from sitl.control.mixer import allocation_matrix
from sitl.vehicle import Vehicle


def _fit_gain(f: np.ndarray, v: np.ndarray, lo: float, hi: float) -> float:
    """The k that brings f + k v closest to within [lo, hi] (the most saturated rotor inside),
    for a direction v whose entries all have the same sign or are equal (collective)."""
    k_lo, k_hi = 0.0, 0.0  # the most negative and positive corrections any rotor asks for
    for fj, vj in zip(f, v, strict=True):
        if abs(vj) < 1e-12:
            continue
        if fj < lo:
            k = (lo - fj) / vj
        elif fj > hi:
            k = (hi - fj) / vj
        else:
            continue
        k_lo, k_hi = min(k_lo, k), max(k_hi, k)
    # rotors saturated both ways: split the difference (that is what "minimize" means here)
    return k_lo + k_hi


class SequentialDesaturation:
    """Collective thrust (N) and body moment (N·m, FRD) to rotor speeds (rad/s)."""

    def __init__(self, vehicle: Vehicle, airmode: bool = True, yaw_thrust_margin: float = 0.15):
        self.allocation = allocation_matrix(vehicle)
        self.inverse = np.linalg.inv(self.allocation)
        self.k_t = vehicle.k_t
        self.f_min = vehicle.k_t * vehicle.omega_min**2
        self.f_max = vehicle.k_t * vehicle.omega_max**2
        self.airmode = airmode
        self.yaw_thrust_margin = yaw_thrust_margin

    def forces(self, thrust: float, moment) -> np.ndarray:
        """Rotor thrusts (N) for the demand, desaturated as the module docstring says."""
        lo, hi = self.f_min, self.f_max
        col = self.inverse[:, 0]
        f_rp = self.inverse[:, 1] * moment[0] + self.inverse[:, 2] * moment[1]
        f = col * thrust + f_rp
        # 1. the collective gives way to roll and pitch
        k = _fit_gain(f, col, lo, hi)
        if self.airmode:
            f = f + k * col
            spread = f_rp.max() - f_rp.min()
            if spread > hi - lo:  # roll/pitch alone exceed the rotor range: scale them to fit
                f_rp = f_rp * (hi - lo) / spread
                f = col * (0.5 * (hi + lo) / col.mean()) + f_rp - f_rp.mean()
        else:
            # PX4 without airmode only ever lowers the collective, then scales roll/pitch down
            # (about the collective) until the rotors fit
            base = col * thrust + min(k, 0.0) * col
            share = 1.0
            for b, r in zip(base, f_rp, strict=True):
                if b + r > hi and r > 0.0:
                    share = min(share, max(0.0, (hi - b) / r))
                elif b + r < lo and r < 0.0:
                    share = min(share, max(0.0, (lo - b) / r))
            f = base + share * f_rp
        # 2. yaw last: a bounded further slide of the collective, then the share that fits
        f_yaw = self.inverse[:, 3] * moment[2]
        trial = f + f_yaw
        if trial.min() < lo or trial.max() > hi:
            k = _fit_gain(trial, col, lo, hi)
            margin = self.yaw_thrust_margin * (hi - lo) / max(col.mean(), 1e-12)
            k = min(max(k, -margin), margin if self.airmode else 0.0)
            f = f + k * col
            share = 1.0
            for fb, fy in zip(f, f_yaw, strict=True):
                if fy > 0.0 and fb + fy > hi:
                    share = min(share, max(0.0, (hi - fb) / fy))
                elif fy < 0.0 and fb + fy < lo:
                    share = min(share, max(0.0, (lo - fb) / fy))
            trial = f + share * f_yaw
        # 3. clip what is left
        return np.clip(trial, lo, hi)

    def rotor_speeds(self, thrust: float, moment) -> np.ndarray:
        return np.sqrt(self.forces(thrust, moment) / self.k_t)

    def achieved(self, forces: np.ndarray) -> np.ndarray:
        """[T, M_x, M_y, M_z] that rotor thrusts ``forces`` (N) produce."""
        return self.allocation @ forces
