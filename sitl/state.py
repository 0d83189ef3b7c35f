"""The vehicle's state as its readers see it: named, read-only, live.

The simulator integrates one flat state vector ``y`` (layout: ``sitl.physics.model``); what
reads the vehicle (sensors, the autopilot, the server's telemetry and estimator feed, studies)
reads it through :class:`StateView`, never by slicing ``y``. The view shares ``y``'s memory
(so it follows every step with no copy) but cannot write it: a reader that tries gets
numpy's "assignment destination is read-only". ``sitl.effects.Snapshot`` is the other reading,
a frozen copy at one instant with the contacts and accelerations, handed to effects.

:class:`SimulatedVehicle` is what a sensor needs of the simulated vehicle (the
``sitl.simulator.Simulator`` is one): sensors type against it, so ``sitl.sensors`` sits below
the simulator and never imports it; so does the autopilot (``sitl.control``).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from sitl.effects import EffectHooks, Snapshot
from sitl.physics.model import ROTOR, ModelArrays, P, Q, V, W
from sitl.rotations import quat_rotate
from sitl.vehicle import Vehicle


class StateView:
    """Read-only named fields of a state vector ``y`` (NED inertial, FRD body, SI units).

    Each field is a view of ``y`` (no copy): copy it to keep a value across a step.
    """

    __slots__ = ("_y",)

    def __init__(self, y: np.ndarray):
        ro = y.view()
        ro.flags.writeable = False
        self._y = ro

    def tolist(self) -> list[float]:
        """The whole state as Python floats (index it with P, V, Q, W, ROTOR): the same values,
        for a reader whose per-element arithmetic numpy's scalars would slow down."""
        return self._y.tolist()

    @property
    def position(self) -> np.ndarray:
        """CM position, NED (m)."""
        return self._y[P]

    @property
    def body_velocity(self) -> np.ndarray:
        """CM velocity, FRD body components (m/s)."""
        return self._y[V]

    @property
    def velocity(self) -> np.ndarray:
        """CM velocity, NED (m/s): the body velocity rotated by the attitude (a new array)."""
        return quat_rotate(self._y[Q], self._y[V])

    @property
    def quaternion(self) -> np.ndarray:
        """Attitude, body FRD → NED (w, x, y, z)."""
        return self._y[Q]

    @property
    def body_rates(self) -> np.ndarray:
        """Angular velocity ω, FRD (rad/s)."""
        return self._y[W]

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Actual rotor speeds Ω (rad/s)."""
        return self._y[ROTOR]


class SimulatedVehicle(Protocol):
    """What a sensor or the autopilot reads of the simulated vehicle
    (``sitl.simulator.Simulator`` is one)."""

    t: float  # s
    state: StateView
    vehicle: Vehicle  # the airframe the controllers were tuned for (mass, inertia, mixer)
    model: ModelArrays  # the plant's constants (gravity, m/s²)
    effects: list[EffectHooks]

    def state_derivative(self) -> np.ndarray:
        """dy/dt now (layout ``sitl.physics.model``: index it with P, V, Q, W, ROTOR)."""
        ...

    def snapshot(self) -> Snapshot: ...
