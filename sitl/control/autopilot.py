"""The simulated autopilot: the §3.1.2 and §4.2.3 controllers and the mixer at 200 Hz.

Two modes, as the thesis uses them:

* ``"attitude"``: attitude PID holding a roll/pitch setpoint and a yaw-rate setpoint, with the
  double-loop altitude hold (Chapter 3, and the approach phase of the Navi reconstructions);
* ``"position"``: Mellinger–Kumar position and attitude control to a NED position and heading
  setpoint (the PX4-like position controller of §4.2.3).

The controllers read the true state (perfect estimation, as in the thesis's simulations).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl.control.altitude_hold import AltitudeHold
from sitl.control.attitude_pid import AttitudePid
from sitl.control.gains import ControllerParams
from sitl.control.mellinger_kumar import MellingerKumar
from sitl.control.mixer import Mixer
from sitl.rotations import euler_from_quat
from sitl.simulator import Simulator


@dataclass
class Setpoint:
    """What the autopilot is asked to hold. Angles rad, positions NED m."""

    mode: str = "attitude"  # "attitude" or "position"
    roll: float = 0.0
    pitch: float = 0.0
    yaw_rate: float = 0.0
    position: np.ndarray | None = None
    yaw: float = 0.0


class Autopilot:
    def __init__(self, sim: Simulator, params: ControllerParams):
        v = sim.vehicle
        self.sim = sim
        self.params = params
        self.dt = 1.0 / params.rate
        self.attitude = AttitudePid(params.attitude, v.inertia)
        self.altitude = AltitudeHold(
            params.altitude, v.mass, sim.model.gravity, params.altitude_setpoint
        )
        self.position = MellingerKumar(params.mellinger_kumar, v.mass, v.inertia, sim.model.gravity)
        self.mixer = Mixer(v)
        self.setpoint = Setpoint()

    def update(self) -> np.ndarray:
        """One control period: rotor speed commands (rad/s) from the current state."""
        sim = self.sim
        sp = self.setpoint
        if sp.mode == "attitude":
            # the state as Python floats: the same values, without numpy's per-element cost
            y = sim.y.tolist()
            q = y[6:10]
            euler = euler_from_quat(q)
            moment = self.attitude.moment(sp.roll, sp.pitch, sp.yaw_rate, euler, y[10:13], self.dt)
            tilt_cos = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])  # cos φ cos θ = R_zz
            thrust = self.altitude.update(y[2], _vertical_velocity(q, y[3:6]), tilt_cos, self.dt)
        elif sp.mode == "position":
            q = sim.y[6:10]
            rates = sim.y[10:13]
            thrust, moment, _ = self.position.update(
                sp.position, sp.yaw, sim.y[0:3], sim.velocity, q, rates, self.dt
            )
        else:
            raise ValueError(f"unknown autopilot mode {sp.mode!r} (use 'attitude' or 'position')")
        return self.mixer.rotor_speeds(thrust, moment)


def _vertical_velocity(q, v) -> float:
    """The NED z component of q ⊙ v (sitl.rotations.quat_rotate's third, the same operations)."""
    w, x, y, z = q
    v0, v1, v2 = v
    t0, t1, t2 = 2.0 * (y * v2 - z * v1), 2.0 * (z * v0 - x * v2), 2.0 * (x * v1 - y * v0)
    return v2 + w * t2 + (x * t1 - y * t0)
