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

import math

import numpy as np

from sitl.control.mixer import allocation_matrix
from sitl.vehicle import Vehicle


def _mean4(a: list[float]) -> float:
    """numpy's mean of a 4-vector, bit for bit (its pairwise sum adds fewer than 8 values in
    order)."""
    return (((a[0] + a[1]) + a[2]) + a[3]) / 4


def min_(a: float, b: float) -> float:
    """numpy's minimum of two numbers that are not NaN: a if a < b, else b."""
    return a if a < b else b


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
        # P's columns (collective, roll, pitch, yaw) as floats, and the collective's mean
        self._columns = tuple(tuple(self.inverse[:, i].tolist()) for i in range(4))
        self._col_mean = float(self.inverse[:, 0].mean())
        self.k_t = vehicle.k_t
        self.f_min = vehicle.k_t * vehicle.omega_min**2
        self.f_max = vehicle.k_t * vehicle.omega_max**2
        self.airmode = airmode
        self.yaw_thrust_margin = yaw_thrust_margin

    def forces(self, thrust: float, moment) -> np.ndarray:
        """Rotor thrusts (N) for the demand, desaturated as the module docstring says."""
        return np.array(self._forces(thrust, moment))

    def _forces(self, thrust: float, moment) -> list[float]:
        # Plain floats on the four rotors (numpy's per-call cost on 4-vectors is most of the
        # work), each value by the IEEE operations, in the order, of the array expressions
        # f_rp = P[:,1] M_x + P[:,2] M_y, f = P[:,0] T + f_rp, ... of the steps above; a mean
        # is numpy's 4-element sum, ((a0 + a1) + a2) + a3, over 4.
        lo, hi = self.f_min, self.f_max
        col, c_x, c_y, c_z = self._columns
        m_x, m_y, m_z = float(moment[0]), float(moment[1]), float(moment[2])
        f_rp = [a * m_x + b * m_y for a, b in zip(c_x, c_y, strict=True)]
        f = [c * thrust + r for c, r in zip(col, f_rp, strict=True)]
        col_mean = self._col_mean
        # 1. the collective gives way to roll and pitch
        k = _fit_gain(f, col, lo, hi)
        if self.airmode:
            f = [fj + k * c for fj, c in zip(f, col, strict=True)]
            spread = max(f_rp) - min(f_rp)
            if spread > hi - lo:  # roll/pitch alone exceed the rotor range: scale them to fit
                f_rp = [r * (hi - lo) / spread for r in f_rp]
                rp_mean = _mean4(f_rp)
                s = 0.5 * (hi + lo) / col_mean
                f = [c * s + r - rp_mean for c, r in zip(col, f_rp, strict=True)]
        else:
            # PX4 without airmode only ever lowers the collective, then scales roll/pitch down
            # (about the collective) until the rotors fit
            k0 = min(k, 0.0)
            base = [c * thrust + k0 * c for c in col]
            share = 1.0
            for b, r in zip(base, f_rp, strict=True):
                if b + r > hi and r > 0.0:
                    share = min(share, max(0.0, (hi - b) / r))
                elif b + r < lo and r < 0.0:
                    share = min(share, max(0.0, (lo - b) / r))
            f = [b + share * r for b, r in zip(base, f_rp, strict=True)]
        # 2. yaw last: a bounded further slide of the collective, then the share that fits
        f_yaw = [c * m_z for c in c_z]
        trial = [fj + y for fj, y in zip(f, f_yaw, strict=True)]
        if min(trial) < lo or max(trial) > hi:
            k = _fit_gain(trial, col, lo, hi)
            margin = self.yaw_thrust_margin * (hi - lo) / max(col_mean, 1e-12)
            k = min(max(k, -margin), margin if self.airmode else 0.0)
            f = [fj + k * c for fj, c in zip(f, col, strict=True)]
            share = 1.0
            for fb, fy in zip(f, f_yaw, strict=True):
                if fy > 0.0 and fb + fy > hi:
                    share = min(share, max(0.0, (hi - fb) / fy))
                elif fy < 0.0 and fb + fy < lo:
                    share = min(share, max(0.0, (lo - fb) / fy))
            trial = [fj + share * y for fj, y in zip(f, f_yaw, strict=True)]
        # 3. clip what is left (as np.clip: NaN stays, max(x, lo) is lo unless x > lo)
        return [x if x != x else min_(x if x > lo else lo, hi) for x in trial]

    def rotor_speeds(self, thrust: float, moment) -> np.ndarray:
        k_t = self.k_t
        return np.array([math.sqrt(f / k_t) for f in self._forces(thrust, moment)])

    def achieved(self, forces: np.ndarray) -> np.ndarray:
        """[T, M_x, M_y, M_z] that rotor thrusts ``forces`` (N) produce."""
        return self.allocation @ forces
