"""The PX4-like vehicle side of the SITL: arming, flight modes, offboard, and the controllers.

No I/O here: the server hands in decoded commands and setpoints with the simulated time, and
asks once per 200 Hz sample for the rotor commands. Offboard follows PX4's rules:

* every SET_ATTITUDE_TARGET / SET_POSITION_TARGET_LOCAL_NED refreshes the offboard heartbeat,
  in any mode, but is acted on only in OFFBOARD;
* OFFBOARD can be entered only while that stream is fresh (younger than COM_OF_LOSS_T);
* in OFFBOARD, a stream older than COM_OF_LOSS_T triggers the loss action COM_OBL_RC_ACT
  (0 position, 1 altitude, 4 land, 5 hold, 7 disarm; PX4's default 0) and a STATUSTEXT.

Thrust in SET_ATTITUDE_TARGET is normalized: 1 is the largest collective thrust, 4 k_t Ω_max²
(PX4 maps it to motor outputs; here the map is linear in force).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.control.allocation import SequentialDesaturation
from sitl.control.altitude_hold import AltitudeHold
from sitl.control.attitude_pid import AttitudePid
from sitl.control.gains import ControllerParams
from sitl.control.mellinger_kumar import MellingerKumar
from sitl.control.mixer import Mixer
from sitl.control.px4_attitude import Px4AttitudeControl
from sitl.rotations import euler_from_quat, rotation_matrix
from sitl.server.px4 import Mode
from sitl.simulator import Simulator

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

# PARAM defaults that PX4 users know
COM_OF_LOSS_T = 1.0  # s
COM_OBL_RC_ACT = 0  # position
MIS_TAKEOFF_ALT = 2.5  # m
MPC_TKO_SPEED = 1.5  # m/s
MPC_LAND_SPEED = 0.7  # m/s
MPC_ACC_HOR_MAX = 5.0  # m/s², PX4's default limit of horizontal acceleration in position control
MPC_ACC_UP_MAX = 4.0  # m/s², PX4's default limits of vertical acceleration, up and down
MPC_ACC_DOWN_MAX = 3.0
TAKEOFF_BRAKE = 1.0  # m/s², deceleration of the take-off target near the take-off altitude


@dataclass
class OffboardSetpoint:
    """The last offboard setpoint, NED/FRD, SI; None fields were masked out (type_mask)."""

    kind: str  # "attitude" or "position"
    t: float  # s, simulated time of arrival
    q: np.ndarray | None = None  # attitude, body→NED
    rates: np.ndarray | None = None  # rad/s FRD (None: not given)
    thrust: float | None = None  # 0..1
    position: np.ndarray | None = None  # m NED, per axis NaN when masked
    velocity: np.ndarray | None = None  # m/s NED, per axis NaN when masked
    yaw: float | None = None  # rad


class Commander:
    """Modes, arming and the controllers for one simulated vehicle."""

    def __init__(self, sim: Simulator, controllers: ControllerParams):
        v = sim.vehicle
        self.sim = sim
        self.ctl = controllers
        self.dt = 1.0 / controllers.rate
        self.attitude = AttitudePid(controllers.attitude, v.inertia)
        self.altitude = AltitudeHold(
            controllers.altitude, v.mass, sim.model.gravity, controllers.altitude_setpoint
        )
        self.position = MellingerKumar(
            controllers.mellinger_kumar, v.mass, v.inertia, sim.model.gravity
        )
        self.mixer = Mixer(v)
        # offboard attitude and rate setpoints go through PX4's attitude/rate loops and its
        # desaturating allocation (roll/pitch kept, yaw then collective given up)
        self.px4_attitude = Px4AttitudeControl(controllers.px4_attitude, v.inertia)
        self.allocator = SequentialDesaturation(v, airmode=controllers.airmode)
        self.thrust_max = 4.0 * v.k_t * v.omega_max**2  # N
        self.hover_thrust = v.mass * sim.model.gravity / self.thrust_max  # normalized, 0..1
        self.armed = False
        self.landed = True
        self.mode = Mode.POSCTL
        self.params = {
            "COM_OF_LOSS_T": COM_OF_LOSS_T,
            "COM_OBL_RC_ACT": COM_OBL_RC_ACT,
            "MIS_TAKEOFF_ALT": MIS_TAKEOFF_ALT,
            "MPC_TKO_SPEED": MPC_TKO_SPEED,
            "MPC_LAND_SPEED": MPC_LAND_SPEED,
            "MPC_ACC_HOR_MAX": MPC_ACC_HOR_MAX,
            "MPC_ACC_UP_MAX": MPC_ACC_UP_MAX,
            "MPC_ACC_DOWN_MAX": MPC_ACC_DOWN_MAX,
        }
        self.offboard: OffboardSetpoint | None = None
        self.offboard_lost_at = math.nan  # s, simulated time of the last loss of offboard
        self.hold_position = np.zeros(3)
        self.hold_yaw = 0.0
        self.altctl_setpoint = (0.0, 0.0, 0.0)  # roll (rad), pitch (rad), yaw rate (rad/s)
        self.takeoff_target = np.zeros(3)
        self._ramp_z = 0.0  # m NED, the moving vertical target of take-off and landing
        self.position_target: np.ndarray | None = None  # scenario-driven target in POSCTL
        self.messages: list[tuple[int, str]] = []  # (MAV_SEVERITY, text) to send
        self.last_thrust = 0.0

    # ----- helpers -----------------------------------------------------------------------
    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (MAV_SEVERITY: 4 warning, 5 notice, 6 info)."""
        self.messages.append((severity, text))

    def _yaw(self) -> float:
        return euler_from_quat(self.sim.y[6:10])[2]

    def _capture_hold(self) -> None:
        self.hold_position = self.sim.y[0:3].copy()
        self.hold_yaw = self._yaw()
        self.position_target = None

    def set_mode(self, mode: Mode, reason: str = "") -> None:
        if mode in (Mode.POSCTL, Mode.HOLD) and mode != self.mode:
            self._capture_hold()
        if mode == Mode.ALTCTL and mode != self.mode:
            self.altitude.height_sp = -self.sim.y[2]
        if mode == Mode.OFFBOARD and mode != self.mode:
            self.px4_attitude.reset()
        self.mode = mode
        if reason:
            self.say(6, f"{reason}: {mode.label} mode")

    def offboard_fresh(self, t: float) -> bool:
        return self.offboard is not None and t - self.offboard.t <= self.params["COM_OF_LOSS_T"]

    # ----- commands ----------------------------------------------------------------------
    def arm(self, arm: bool, force: bool = False) -> int:
        if arm == self.armed:
            return ACCEPTED
        if not arm and not self.landed and not force:
            self.say(4, "Disarming denied: not landed")
            return DENIED
        self.armed = arm
        if arm:
            self.say(6, "Armed by external command")
            for pid in (self.attitude.roll, self.attitude.pitch, self.attitude.yaw_rate):
                pid.reset()
            self.position.reset()
            self._capture_hold()
        else:
            self.say(6, "Disarmed by external command")
        return ACCEPTED

    def request_mode(self, mode: Mode, t: float) -> int:
        if mode == Mode.OFFBOARD and not self.offboard_fresh(t):
            self.say(4, "Switching to Offboard is currently not available: no setpoint stream")
            return TEMPORARILY_REJECTED
        if mode == Mode.TAKEOFF:
            return self.takeoff(math.nan, t)
        self.set_mode(mode)
        return ACCEPTED

    def takeoff(self, altitude: float, t: float) -> int:
        """Climb to ``altitude`` (m above home; NaN or below MIS_TAKEOFF_ALT: MIS_TAKEOFF_ALT)."""
        if not self.armed:
            self.say(4, "Takeoff denied: disarmed")
            return DENIED
        # As PX4's navigator: MIS_TAKEOFF_ALT is both the default and the minimum.
        alt = self.params["MIS_TAKEOFF_ALT"]
        if math.isfinite(altitude) and altitude > alt:
            alt = altitude
        self.takeoff_target = np.array([self.sim.y[0], self.sim.y[1], -alt])
        self._ramp_z = self.sim.y[2]
        self.hold_yaw = self._yaw()
        self.set_mode(Mode.TAKEOFF)
        self.say(6, f"Takeoff to {alt:.1f} m")
        return ACCEPTED

    def land(self) -> int:
        if not self.armed:
            return DENIED
        self.set_mode(Mode.LAND)
        self._capture_hold()
        self._ramp_z = self.sim.y[2]
        self.say(6, "Landing")
        return ACCEPTED

    def setpoint(self, sp: OffboardSetpoint) -> None:
        """A validated offboard setpoint: it refreshes the stream whatever the mode."""
        self.offboard = sp

    # ----- one control period --------------------------------------------------------------
    def update(self, t: float) -> np.ndarray:
        """Rotor speed commands (rad/s) for the next sample at simulated time ``t`` (s)."""
        if self.mode == Mode.OFFBOARD and not self.offboard_fresh(t):
            self.offboard_lost_at = t
            self._offboard_lost()
        if not self.armed:
            self.last_thrust = 0.0
            return np.zeros(4)
        sim = self.sim
        q, rates, pos, vel = sim.y[6:10], sim.y[10:13], sim.y[0:3], sim.velocity
        if self.mode == Mode.ALTCTL:
            roll, pitch, yaw_rate = self.altctl_setpoint
            moment = self.attitude.update(roll, pitch, yaw_rate, euler_from_quat(q), rates, self.dt)
            tilt_cos = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
            thrust = self.altitude.update(pos[2], vel[2], tilt_cos, self.dt)
        elif (
            self.mode == Mode.OFFBOARD
            and self.offboard is not None
            and self.offboard.kind == "attitude"
            and self.ctl.offboard_attitude == "px4"
        ):
            thrust, moment = self._offboard_attitude(q, rates)
            self.last_thrust = thrust
            return self.allocator.rotor_speeds(thrust, moment)
        elif self.mode == Mode.OFFBOARD:
            thrust, moment = self._offboard_control(q, rates, pos, vel)
        else:
            target, vel_sp, yaw = self._guidance(pos)
            thrust, moment, _ = self.position.update(
                target, yaw, pos, vel, q, rates, self.dt, vel_sp,
                acc_xy_max=self.params["MPC_ACC_HOR_MAX"],
                acc_z_limits=(self.params["MPC_ACC_UP_MAX"], self.params["MPC_ACC_DOWN_MAX"]),
            )  # fmt: skip
        self.last_thrust = thrust
        return self.mixer.rotor_speeds(thrust, moment)

    def _guidance(self, pos):
        """Position target (NED), velocity feed-forward and yaw for the position-held modes.

        Take-off and landing move the target vertically at MPC_TKO_SPEED / MPC_LAND_SPEED with
        that speed as feed-forward, as PX4's smooth take-off and landing do.
        """
        if self.mode == Mode.TAKEOFF:
            # The target climbs at MPC_TKO_SPEED and brakes at TAKEOFF_BRAKE (v² = 2 a d) on
            # the way in, so that the vehicle arrives without overshoot, as PX4's smoothed
            # take-off does; a target that stops dead would leave the controller overshooting.
            remaining = self._ramp_z - self.takeoff_target[2]
            speed = min(self.params["MPC_TKO_SPEED"], math.sqrt(2.0 * TAKEOFF_BRAKE * remaining))
            self._ramp_z = max(self.takeoff_target[2], self._ramp_z - speed * self.dt)
            climbing = self._ramp_z > self.takeoff_target[2]
            if not climbing and abs(pos[2] - self.takeoff_target[2]) < 0.1:
                self.set_mode(Mode.HOLD, "Takeoff complete")
            target = np.array([self.takeoff_target[0], self.takeoff_target[1], self._ramp_z])
            return target, np.array([0.0, 0.0, -speed if climbing else 0.0]), self.hold_yaw
        if self.mode == Mode.LAND:
            speed = self.params["MPC_LAND_SPEED"]
            self._ramp_z += speed * self.dt
            target = np.array([self.hold_position[0], self.hold_position[1], self._ramp_z])
            return target, np.array([0.0, 0.0, speed]), self.hold_yaw
        if self.position_target is not None:
            return self.position_target, None, self.hold_yaw
        return self.hold_position, None, self.hold_yaw

    def _offboard_attitude(self, q, rates):
        """SET_ATTITUDE_TARGET in OFFBOARD: collective (N) and moment (N·m) from PX4's attitude
        loop (an attitude, with any yaw rate as feed-forward) or its rate loop (rates only)."""
        sp = self.offboard
        thrust = (
            self.sim.vehicle.mass * self.sim.model.gravity
            if sp.thrust is None
            else (sp.thrust * self.thrust_max)
        )
        moment = self.px4_attitude.update(q, rates, self.dt, q_d=sp.q, rate_sp=sp.rates)
        return thrust, moment

    def _offboard_control(self, q, rates, pos, vel):
        sp = self.offboard
        if sp.kind == "attitude":  # offboard_attitude = "mellinger_kumar" (the comparison)
            r = rotation_matrix(q)
            thrust = (
                self.sim.vehicle.mass * self.sim.model.gravity
                if sp.thrust is None
                else (sp.thrust * self.thrust_max)
            )
            r_d = rotation_matrix(sp.q) if sp.q is not None else None
            rates_sp = sp.rates if sp.rates is not None else np.zeros(3)
            return thrust, self.position.attitude_moment(r, rates, r_d, rates_sp)
        target = np.where(np.isnan(sp.position), pos, sp.position)
        vel_sp = np.where(np.isnan(sp.velocity), 0.0, sp.velocity)
        yaw = self._yaw() if sp.yaw is None else sp.yaw
        thrust, moment, _ = self.position.update(
            target, yaw, pos, vel, q, rates, self.dt, vel_sp,
            acc_xy_max=self.params["MPC_ACC_HOR_MAX"],
            acc_z_limits=(self.params["MPC_ACC_UP_MAX"], self.params["MPC_ACC_DOWN_MAX"]),
        )  # fmt: skip
        return thrust, moment

    def _offboard_lost(self) -> None:
        action = int(self.params["COM_OBL_RC_ACT"])
        mode = {1: Mode.ALTCTL, 4: Mode.LAND, 5: Mode.HOLD}.get(action, Mode.POSCTL)
        if action == 1:
            self.altctl_setpoint = (0.0, 0.0, 0.0)
        if action == 7:
            self.say(4, "Offboard control lost: disarming")
            self.armed = False
            self.set_mode(Mode.POSCTL)
            return
        self.set_mode(mode, "Offboard control lost, switching")

    # ----- ground ----------------------------------------------------------------------------
    def touched_down(self) -> None:
        """Called by the server when the vehicle settles on the ground."""
        self.landed = True
        if self.mode == Mode.LAND and self.armed:
            self.armed = False
            self.say(6, "Landing detected, disarmed")
            self.set_mode(Mode.POSCTL)

    def lifted_off(self) -> None:
        self.landed = False
