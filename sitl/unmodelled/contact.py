"""Contact effects the Hunt–Crossley model of Chapter 2 leaves out."""

from __future__ import annotations

import numpy as np

from sitl.effects import Effect, Snapshot
from sitl.rotations import quat_rotate_inv


class TransverseCompliance(Effect):
    """Bumpers that bend transversely to the propeller plane (§4.1.5, §6.2).

    The thesis saw Spiri's bumpers deform "in the direction transverse to the propeller plane"
    and its snap mounts give "flexibility and play in the transverse direction". Modelled as a
    linear compliance along body z: the body-z component F_z of bumper j's contact force
    (normal plus friction) moves its contact point by s = compliance · F_z along body z, so the
    force acts with a longer or shorter arm: the added moment is (s e_z) × F (FRD, N·m).

    ``compliance`` in m/N (1e-4 m/N: 5 mm under 50 N).
    """

    def __init__(self, compliance: float, walls):
        if not 0.0 <= compliance <= 2e-3:
            raise ValueError(f"compliance must be within [0, 2e-3] m/N, got {compliance}")
        self.compliance = float(compliance)
        self.normals = np.array([w.normal for w in walls], dtype=float)  # (n, 3) NED

    def wrench(self, snap: Snapshot):
        if snap.contact is None or self.compliance == 0.0:
            return None
        moment = np.zeros(3)
        for j, k in zip(*np.nonzero(snap.in_contact), strict=True):
            c = snap.contact[j, k]
            f_ned = c[2] * self.normals[k] + c[3:6]
            f = quat_rotate_inv(snap.quaternion, f_ned)  # FRD
            shift = np.array([0.0, 0.0, self.compliance * f[2]])
            moment += np.cross(shift, f)
        return np.zeros(3), moment
