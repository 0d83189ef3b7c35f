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
from pymavlink.dialects.v20 import common as mavlink

from sitl.control.allocation import SequentialDesaturation
from sitl.control.altitude_hold import AltitudeHold
from sitl.control.attitude_pid import AttitudePid
from sitl.control.gains import ControllerParams
from sitl.control.mellinger_kumar import MellingerKumar
from sitl.control.mixer import Mixer
from sitl.control.px4_attitude import Px4AttitudeControl
from sitl.rotations import euler_from_quat, rotation_matrix
from sitl.server.guided import GuidedTarget
from sitl.server.navigator import Navigator
from sitl.server.px4 import Mode
from sitl.simulator import Simulator

# MAV_RESULT
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED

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
COM_DISARM_LAND = 2.0  # s after touch-down in Land, Return or a mission's landing (−1: never)
MPC_XY_CRUISE = 5.0  # m/s, horizontal speed of missions, Return and DO_REPOSITION
MPC_ACC_HOR = 3.0  # m/s², acceleration and braking of those legs
MPC_Z_V_AUTO_UP = 3.0  # m/s, climb and descent speeds of auto legs
MPC_Z_V_AUTO_DN = 1.5
# PX4's NAV_ACC_RAD (10 m) and RTL_RETURN_ALT (60 m) are outdoor sizes; the thesis's vehicle
# flies metres from a wall in a lab, so the SITL's defaults are lab sizes.
NAV_ACC_RAD = 0.25  # m, waypoint acceptance radius (an item's param 2 overrides it)
RTL_RETURN_ALT = 3.0  # m above home: Return climbs to this first (or stays higher)
# PX4's limits on every auto leg and its jerk-limited profile (PX4's defaults)
MPC_XY_VEL_MAX = 12.0  # m/s
MPC_Z_VEL_MAX_UP = 3.0  # m/s
MPC_Z_VEL_MAX_DN = 1.5  # m/s
MPC_JERK_AUTO = 4.0  # m/s³
# PX4's link-loss settings that MAVSDK's examples read and set. This SITL has no RC link, so
# COM_RC_LOSS_T and NAV_RCL_ACT never act; NAV_DLL_ACT 0 (PX4's default) is "disabled".
COM_RC_LOSS_T = 0.5  # s
NAV_RCL_ACT = 2  # Return
NAV_DLL_ACT = 0  # disabled
COM_DL_LOSS_T = 10.0  # s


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
    yaw_rate: float | None = None  # rad/s, used when no yaw is given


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
            "COM_DISARM_LAND": COM_DISARM_LAND,
            "MPC_XY_CRUISE": MPC_XY_CRUISE,
            "MPC_ACC_HOR": MPC_ACC_HOR,
            "MPC_Z_V_AUTO_UP": MPC_Z_V_AUTO_UP,
            "MPC_Z_V_AUTO_DN": MPC_Z_V_AUTO_DN,
            "NAV_ACC_RAD": NAV_ACC_RAD,
            "RTL_RETURN_ALT": RTL_RETURN_ALT,
            "MPC_XY_VEL_MAX": MPC_XY_VEL_MAX,
            "MPC_Z_VEL_MAX_UP": MPC_Z_VEL_MAX_UP,
            "MPC_Z_VEL_MAX_DN": MPC_Z_VEL_MAX_DN,
            "MPC_JERK_AUTO": MPC_JERK_AUTO,
            "COM_RC_LOSS_T": COM_RC_LOSS_T,
            "NAV_RCL_ACT": NAV_RCL_ACT,
            "NAV_DLL_ACT": NAV_DLL_ACT,
            "COM_DL_LOSS_T": COM_DL_LOSS_T,
        }
        self.nav = Navigator(self.params, self.say)
        self.home = sim.y[0:3].copy()  # m NED: where the vehicle last armed on the ground
        self.disarm_at = math.inf  # s, simulated time of the auto-disarm after landing
        self.mission = None  # the mission plan (sitl.server.mission.MissionProtocol), if any
        self.mission_first = 0  # the first item a mission flies (ArduCopter: 1, 0 is home)
        # what the controllers fly on: (position m NED, velocity m/s NED, q body→NED, rates
        # rad/s FRD) from the server's estimator, or None for the true state (perfect estimation)
        self.estimated: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._offboard_yaw: float | None = None  # rad, the moving heading of a yaw-rate setpoint
        self.idle_on_ground = False  # landed by Land/Return/a mission: motors idle, no guidance
        self.landed_at = math.nan  # s, simulated time of the last touch-down
        self.auto_disarmed_at = math.nan  # s, simulated time of the last auto-disarm
        self._mission_version = -1  # the plan version the navigator flies
        self.offboard: OffboardSetpoint | None = None
        self.offboard_lost_at = math.nan  # s, simulated time of the last loss of offboard
        self.hold_position = np.zeros(3)
        self.hold_yaw = 0.0
        self.altctl_setpoint = (0.0, 0.0, 0.0)  # roll (rad), pitch (rad), yaw rate (rad/s)
        self.takeoff_target = np.zeros(3)
        self.takeoff_then = Mode.HOLD  # the mode a finished take-off holds in
        # ArduCopter GUIDED's moving target (velocity, acceleration or position + velocity), and
        # its yaw rate (rad/s, simulated time of arrival); None: none (sitl.server.guided)
        self.guided: GuidedTarget | None = None
        self.guided_yaw_rate: tuple[float, float] | None = None
        self._ramp_z = 0.0  # m NED, the moving vertical target of take-off and landing
        self.position_target: np.ndarray | None = None  # scenario-driven target in POSCTL
        self.messages: list[tuple[int, str]] = []  # (MAV_SEVERITY, text) to send
        # what a stale setpoint stream does in OFFBOARD (an autopilot personality may differ)
        self.on_setpoint_lost = self._offboard_lost
        # told (old, new) on every mode change (the ArduCopter personality tracks its number)
        self.on_mode_change = None
        self.last_thrust = 0.0

    # ----- helpers -----------------------------------------------------------------------
    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (MAV_SEVERITY: 4 warning, 5 notice, 6 info)."""
        self.messages.append((severity, text))

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, q, rates) the autopilot believes: its estimate, or the truth."""
        if self.estimated is not None:
            return self.estimated
        y = self.sim.y
        return y[0:3], self.sim.velocity, y[6:10], y[10:13]

    @property
    def position_now(self) -> np.ndarray:
        return np.array(self.state()[0], dtype=float)

    def _yaw(self) -> float:
        return euler_from_quat(self.state()[2])[2]

    def _capture_hold(self) -> None:
        self.hold_position = self.position_now
        self.hold_yaw = self._yaw()
        self.position_target = None

    def set_mode(self, mode: Mode, reason: str = "") -> None:
        if mode != self.mode:
            self.nav.clear()
            self.nav.cruise = None  # a speed change lasts for its mode (Hold, goto and Return
            # fly MPC_XY_CRUISE after a mission's DO_CHANGE_SPEED, as PX4)
            self.idle_on_ground = False
            self.guided = None
            self.guided_yaw_rate = None
        if mode in (Mode.POSCTL, Mode.HOLD) and mode != self.mode:
            self._capture_hold()
        if mode == Mode.ALTCTL and mode != self.mode:
            self.altitude.height_sp = -self.position_now[2]
        if mode == Mode.OFFBOARD and mode != self.mode:
            self.px4_attitude.reset()
        before, self.mode = self.mode, mode
        if mode != before and self.on_mode_change is not None:
            self.on_mode_change(before, mode)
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
        self.disarm_at = math.inf
        self.idle_on_ground = False
        if arm:
            if self.landed:
                self.home = self.position_now  # PX4 sets home where it arms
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
            self.say(4, "Offboard refused: no setpoint stream (send setpoints first)")
            return TEMPORARILY_REJECTED
        if mode == Mode.TAKEOFF:
            return self.takeoff(math.nan, t)
        if mode == Mode.LAND:
            return self.land()
        if mode == Mode.RTL:
            return self.return_to_launch()
        if mode == Mode.MISSION:
            return self.start_mission()
        self.set_mode(mode)
        return ACCEPTED

    def return_to_launch(self) -> int:
        """Return (PX4's RTL): climb to RTL_RETURN_ALT, fly above home, land and disarm."""
        if not self.armed or self.landed:
            self.say(4, "Return refused: not in the air")
            return DENIED
        self.set_mode(Mode.RTL)
        self.nav.start_rtl(self.position_now, self.home)
        self.say(6, "Returning to home")
        return ACCEPTED

    def start_mission(self) -> int:
        """Mission mode: fly the uploaded plan from its current item (taking off if landed)."""
        if self.mission is None or not self.mission.items:
            self.say(4, "Mission refused: no mission uploaded")
            return DENIED
        self.set_mode(Mode.MISSION)
        self.idle_on_ground = False
        self._mission_version = -1  # (re)start it in update(), once armed
        return ACCEPTED

    def _fly_mission(self) -> None:
        m = self.mission
        items = [it.to_local(self.home) for it in m.items]
        m.current = max(m.current, self.mission_first)
        self.nav.start_mission(items, m.current, self.position_now, self.landed, self.home)
        self._mission_version = m.version
        self.say(6, f"Executing mission from item {m.current}")

    def reposition(self, target: np.ndarray, speed: float, yaw: float) -> int:
        """DO_REPOSITION: Hold mode, flying to ``target`` (m NED, NaN: stay on that axis)."""
        if not self.armed or self.landed:
            self.say(4, "Reposition refused: not in the air")
            return DENIED
        pos = self.position_now
        old = self.nav.leg if self.mode == Mode.HOLD and self.guided is None else None
        self.set_mode(Mode.HOLD)
        self.guided = None
        self.nav.cruise = None  # a goto flies its own speed or MPC_XY_CRUISE
        end = np.where(np.isnan(target), pos, target)
        speed = speed if math.isfinite(speed) and speed > 0 else None
        if old is not None and not old.arrived:
            # a new target while under way (a stream of them, as MAVSDK's offboard position or
            # a GCS's repeated goto): the leg goes on from where its target point is, at its
            # speed, as the trajectory generators of PX4 and ArduCopter do, instead of
            # starting again from rest at each one
            here = old.start + old.direction * old.travelled
            moving = old.direction * old.v
            if float(np.linalg.norm(old.end - end)) < 1e-3 and speed in (None, old.speed):
                self.hold_position = end
                if math.isfinite(yaw):
                    self.hold_yaw = yaw
                return ACCEPTED
            self.nav.fly(here, end, speed=speed)
            leg = self.nav.leg
            leg.v = max(0.0, min(float(moving @ leg.direction), leg.v_max))
        else:
            self.nav.fly(pos, end, speed=speed)
        self.hold_position = end
        if math.isfinite(yaw):
            self.hold_yaw = yaw
        return ACCEPTED

    def change_speed(self, kind: float, speed: float) -> int:
        return ACCEPTED if self.nav.change_speed(kind, speed) else UNSUPPORTED

    def takeoff(self, altitude: float, t: float, then: Mode = Mode.HOLD,
                minimum: bool = True) -> int:  # fmt: skip
        """Climb to ``altitude`` (m above home; NaN or below MIS_TAKEOFF_ALT: MIS_TAKEOFF_ALT,
        unless ``minimum`` is False: ArduCopter climbs to what it is given), then hold in
        ``then``."""
        if not self.armed:
            self.say(4, "Takeoff denied: disarmed")
            return DENIED
        # As PX4's navigator: MIS_TAKEOFF_ALT is both the default and the minimum.
        alt = self.params["MIS_TAKEOFF_ALT"]
        if math.isfinite(altitude) and (altitude > alt or not minimum):
            alt = altitude
        self.takeoff_then = then
        pos = self.position_now
        self.takeoff_target = np.array([pos[0], pos[1], self.home[2] - alt])
        self._ramp_z = pos[2]
        self.hold_yaw = self._yaw()
        self.set_mode(Mode.TAKEOFF)
        self.idle_on_ground = False
        self.say(6, f"Takeoff to {alt:.1f} m")
        return ACCEPTED

    def land(self) -> int:
        if not self.armed:
            self.say(4, "Land refused: disarmed")
            return DENIED
        self.set_mode(Mode.LAND)
        self._capture_hold()
        self.nav.land_at(self.position_now)
        self.say(6, "Landing")
        return ACCEPTED

    def guided_target(self, target: GuidedTarget | None, yaw: float | None = None,
                      yaw_rate: float | None = None) -> None:  # fmt: skip
        """ArduCopter GUIDED (Mode.HOLD here): fly ``target`` (None: stop and hold here), turn to
        ``yaw`` (rad) or at ``yaw_rate`` (rad/s, until GUID_TIMEOUT passes without a new one)."""
        if self.mode != Mode.HOLD:  # a target ends a take-off or an attitude target
            self.set_mode(Mode.HOLD)
        self.nav.clear()
        pos, vel = self.state()[0:2]
        if target is None:
            self._capture_hold()
            self.guided = None
        else:
            target.start(pos, vel)
            self.guided = target
        if yaw is not None:
            self.hold_yaw = yaw
        self.guided_yaw_rate = None if yaw_rate is None else (yaw_rate, self.sim.t)

    def setpoint(self, sp: OffboardSetpoint) -> None:
        """A validated offboard setpoint: it refreshes the stream whatever the mode."""
        self.offboard = sp

    # ----- one control period --------------------------------------------------------------
    def update(self, t: float) -> np.ndarray:
        """Rotor speed commands (rad/s) for the next sample at simulated time ``t`` (s)."""
        if self.mode == Mode.OFFBOARD and not self.offboard_fresh(t):
            self.offboard_lost_at = t
            self.on_setpoint_lost()
        if self.mode == Mode.MISSION and self.mission is not None and not self.mission.items:
            # the plan was cleared under the vehicle: PX4's navigator holds where it is
            self.set_mode(Mode.HOLD, "Mission cleared")
        if self.armed and t >= self.disarm_at - 1e-9:
            self.armed, self.disarm_at = False, math.inf
            self.auto_disarmed_at = t
            self.say(6, "Disarmed by auto disarm on land")
            self.set_mode(Mode.POSCTL)
        if not self.armed:
            self.last_thrust = 0.0
            return np.zeros(4)
        if self.landed and self.idle_on_ground:
            # landed at the end of Land, Return or a mission: the motors idle until the
            # auto-disarm (or, with COM_DISARM_LAND −1, until a new take-off), as PX4's
            self.nav.descent = None
            self.last_thrust = 0.0
            return self.mixer.rotor_speeds(0.0, np.zeros(3))
        if self.mode == Mode.MISSION and self.mission is not None:
            if self._mission_version != self.mission.version:
                self._fly_mission()
            if self.nav.rtl_requested:
                self.nav.rtl_requested = False
                self.set_mode(Mode.RTL)
                self.nav.start_rtl(self.position_now, self.home)
            else:
                self.mission.current = self.nav.index if self.nav.index < len(
                    self.mission.items) else len(self.mission.items) - 1  # fmt: skip
        pos, vel, q, rates = self.state()
        if self.mode == Mode.STABILIZED:
            # the pilot's sticks centred: level (the scenario's attitude), the throttle low on
            # the ground and holding the weight (over the tilt) in the air
            roll, pitch, yaw_rate = self.altctl_setpoint
            moment = self.attitude.update(roll, pitch, yaw_rate, euler_from_quat(q), rates, self.dt)
            tilt_cos = max(1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]), 0.5)
            weight = self.sim.vehicle.mass * self.sim.model.gravity
            thrust = 0.0 if self.landed else weight / tilt_cos
        elif self.mode == Mode.ALTCTL:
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
            target, vel_sp, acc_sp, yaw = self._guidance(pos)
            thrust, moment, _ = self.position.update(
                target, yaw, pos, vel, q, rates, self.dt, vel_sp, acc_sp,
                acc_xy_max=self.params["MPC_ACC_HOR_MAX"],
                acc_z_limits=(self.params["MPC_ACC_UP_MAX"], self.params["MPC_ACC_DOWN_MAX"]),
            )  # fmt: skip
        self.last_thrust = thrust
        return self.mixer.rotor_speeds(thrust, moment)

    def _guidance(self, pos):
        """Position target (NED), velocity and acceleration feed-forward (None: none) and yaw for
        the position-held modes.

        Take-off and landing move the target vertically at MPC_TKO_SPEED / MPC_LAND_SPEED with
        that speed as feed-forward, as PX4's smooth take-off and landing do.
        """
        if self.mode == Mode.TAKEOFF:
            # The target climbs at MPC_TKO_SPEED and brakes at TAKEOFF_BRAKE (v² = 2 a d) on
            # the way in, so that the vehicle arrives without overshoot, as PX4's smoothed
            # take-off does; a target that stops dead would leave the controller overshooting.
            remaining = max(self._ramp_z - self.takeoff_target[2], 0.0)  # (0: already above)
            speed = min(self.params["MPC_TKO_SPEED"], math.sqrt(2.0 * TAKEOFF_BRAKE * remaining))
            self._ramp_z = max(self.takeoff_target[2], self._ramp_z - speed * self.dt)
            climbing = self._ramp_z > self.takeoff_target[2]
            if not climbing and abs(pos[2] - self.takeoff_target[2]) < 0.1:
                self.set_mode(self.takeoff_then, "Takeoff complete")
                if self.mode == Mode.POSCTL:
                    self.hold_position = self.takeoff_target.copy()
            target = np.array([self.takeoff_target[0], self.takeoff_target[1], self._ramp_z])
            return target, np.array([0.0, 0.0, -speed if climbing else 0.0]), None, self.hold_yaw
        if self.mode == Mode.HOLD:
            self._turn_guided_yaw()
            if self.guided is not None:
                target, vel_ff, acc_ff = self.guided.step(
                    self.sim.t, self.dt, pos, self.params["COM_OF_LOSS_T"],
                    self.params["MPC_ACC_HOR"], self.params["MPC_ACC_UP_MAX"])  # fmt: skip
                self.hold_position = target
                return target, vel_ff, acc_ff, self.hold_yaw
        if self.mode in (Mode.LAND, Mode.RTL, Mode.MISSION, Mode.HOLD):
            step = self.nav.step(self.mode.name, pos, self.sim.t, self.dt)
            if step is not None:
                target, vel_ff = step
                if self.mode == Mode.HOLD:
                    self.hold_position = self.nav.leg.end if self.nav.leg else self.hold_position
                leg = self.nav.leg if self.nav.descent is None else None
                return target, vel_ff, None if leg is None else leg.acceleration, self.hold_yaw
        if self.position_target is not None:
            return self.position_target, None, None, self.hold_yaw
        return self.hold_position, None, None, self.hold_yaw

    def _turn_guided_yaw(self) -> None:
        """A GUIDED yaw rate turns the held heading, until GUID_TIMEOUT without a new one."""
        if self.guided_yaw_rate is None:
            return
        rate, since = self.guided_yaw_rate
        if self.sim.t - since > self.params["COM_OF_LOSS_T"]:
            self.guided_yaw_rate = None
            return
        self.hold_yaw = (self.hold_yaw + rate * self.dt + math.pi) % (2.0 * math.pi) - math.pi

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
        if sp.yaw is not None:
            yaw = sp.yaw
        elif sp.yaw_rate is not None:  # turn at that rate: a heading target that moves
            if self._offboard_yaw is None:
                self._offboard_yaw = self._yaw()
            self._offboard_yaw += sp.yaw_rate * self.dt
            yaw = self._offboard_yaw
        else:
            yaw = self._yaw()
        if sp.yaw_rate is None or sp.yaw is not None:
            self._offboard_yaw = None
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
        """Called by the server when the vehicle settles on the ground: in Land, Return or a
        mission's landing it disarms COM_DISARM_LAND s later (PX4's auto-disarm; −1: never)."""
        self.landed = True
        self.landed_at = self.sim.t
        landing = self.mode == Mode.LAND or (
            self.mode in (Mode.RTL, Mode.MISSION) and self.nav.descent is not None
        )
        if landing and self.armed:
            self.idle_on_ground = True
            self.say(6, "Landing detected")
            delay = self.params["COM_DISARM_LAND"]
            if delay >= 0:
                self.disarm_at = self.sim.t + delay

    def lifted_off(self) -> None:
        self.landed = False
