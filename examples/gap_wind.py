"""A user's candidate effect for ``crp gap``: a steady wind blowing along the wall normal.

The worked example of docs/gap-effects.md. Load it with

    crp gap effects --effects-module examples/gap_wind.py
    crp gap LOGDIR --effects-module examples/gap_wind.py

Nothing in crp is edited: the module defines an effect (a ``sitl.effects.Effect`` plug-in) and
registers a candidate that wraps it with one bounded parameter.
"""

from __future__ import annotations

import numpy as np

from sitl.effects import Effect
from sitl.gap.candidates import Candidate, Change, Parameter, register
from sitl.rotations import quat_rotate_inv
from sitl.unmodelled.aerodynamics import AIR_DENSITY

CD_AREA = 0.05  # m², C_D·A of a Navi-sized airframe with bumpers


class SteadyWind(Effect):
    """Air moving at ``wind`` (m/s, NED): quadratic drag on the airspeed v − wind, at the CM."""

    def __init__(self, wind):
        self.wind = np.asarray(wind, dtype=float)

    def wrench(self, snap):
        airspeed = snap.velocity - self.wind  # NED, m/s
        force_ned = -0.5 * AIR_DENSITY * CD_AREA * np.linalg.norm(airspeed) * airspeed
        return quat_rotate_inv(snap.quaternion, force_ned), np.zeros(3)  # FRD force, no moment


def build(values, ctx):
    """Parameter values → the change to the simulation: here one effect, same vehicle."""
    if values["speed"] == 0.0:
        return Change(ctx.vehicle, [])
    normal = np.asarray(ctx.walls[0].normal)  # points from the wall into free space
    return Change(ctx.vehicle, [SteadyWind(values["speed"] * normal)])


register(
    Candidate(
        name="steady-wind",
        subsystem="propulsion",
        description="steady wind along the wall normal (> 0 blows away from the wall), m/s",
        parameters=(
            Parameter(
                "speed", "m/s", (-6.0, -4.0, -2.0, 2.0, 4.0, 6.0), nominal=0.0, bounds=(-15.0, 15.0)
            ),
        ),
        build=build,
    )
)
