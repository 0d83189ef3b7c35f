"""The floor under the SITL's vehicle: a flat ground at Z = 0 (NED, so "below" is Z > 0).

Resting, the ground carries the weight: the vehicle stays still (the physics is not stepped)
until the rotors' thrust exceeds it, and its IMU reads −g "up" in body axes (with the IMU's
noise). Flying, a vehicle that reaches Z = 0 moving down is set level on the ground at once
(heading kept, speed over 2 m/s said as a ground impact). Without ground (§5.6.2's "infinite
height" for the recovery campaigns) the vehicle flies through Z = 0.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sitl.physics.model import ROTOR
from sitl.rotations import quat_from_euler, quat_rotate_inv, yaw_from_quat
from sitl.sensors.imu import Imu, ImuSample
from sitl.server.commander import Commander
from sitl.simulator import Simulator

IMPACT_SPEED = 2.0  # m/s: a touch-down faster than this is said (STATUSTEXT CRITICAL)


class Ground:
    def __init__(self, sim: Simulator, cmd: Commander, enabled: bool,
                 statustext: Callable[[int, str], None]):  # fmt: skip
        self.sim = sim
        self.cmd = cmd
        self.enabled = enabled
        self.statustext = statustext
        self.on_ground = True

    def imu_sample(self, imu: Imu) -> ImuSample:
        """The IMU's reading of this sample (at rest: the ground's reaction, not free fall)."""
        sim = self.sim
        s = imu.sample(sim)
        if not self.on_ground:
            return s
        accel = quat_rotate_inv(sim.state.quaternion, [0.0, 0.0, -sim.model.gravity])
        if imu.noise:
            accel = accel + (s.accel - imu.true_specific_force(sim))
        return ImuSample(s.t, accel, s.gyro)

    def advance(self, dt: float, rotor_cmd: np.ndarray) -> None:
        """The physics over one sample of ``dt`` s with the rotor commands (rad/s)."""
        sim = self.sim
        v = sim.vehicle
        if self.on_ground and self.cmd.last_thrust <= v.mass * sim.model.gravity:
            sim.t += dt  # resting: the ground holds the vehicle still
            sim.y[ROTOR] = np.clip(rotor_cmd, v.omega_min, v.omega_max)
            return
        if self.on_ground:
            self.on_ground = False
            self.cmd.lifted_off()
        sim.step(dt, rotor_cmd)
        if self.enabled and sim.state.position[2] >= 0.0 and sim.velocity[2] >= 0.0:
            speed = float(np.linalg.norm(sim.velocity))
            if speed > IMPACT_SPEED:
                self.statustext(2, f"ground impact at {speed:.1f} m/s")
            level = quat_from_euler(0.0, 0.0, yaw_from_quat(sim.state.quaternion))
            x = sim.state
            sim.reset(position=(x.position[0], x.position[1], 0.0), quaternion=level,
                      rotor_speeds=x.rotor_speeds, t=sim.t)  # fmt: skip
            self.on_ground = True
            self.cmd.touched_down()
