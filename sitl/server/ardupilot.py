"""The ArduCopter personality of the SITL (``crp sitl --autopilot ardupilot``).

What a companion, MAVProxy, MAVSDK or Mission Planner sees of ArduCopter, over the same vehicle:

* HEARTBEAT with MAV_AUTOPILOT_ARDUPILOTMEGA, ArduCopter's mode number in ``custom_mode`` and
  its base_mode flags (``crp_onboard.vehicle_state.ARDUCOPTER_MODES``, from ArduPilot's docs);
* the modes STABILIZE (sticks centred: level, the weight held in the air, idle on the ground),
  ALT_HOLD, LOITER, POSHOLD and BRAKE (without sticks all three hold where they are: BRAKE stops
  and holds, which MAVSDK's hold() and offboard.stop() ask for), GUIDED (position, velocity,
  acceleration and attitude targets, take-off, "fly to here": ``sitl.server.ardupilot_guided``),
  GUIDED_NOGPS (SET_ATTITUDE_TARGET), AUTO (the mission, item 0 being home: it starts at item
  1), RTL and LAND; any other number fails (MAV_RESULT_FAILED and a STATUSTEXT, as set_mode());
* mode changes by MAV_CMD_DO_SET_MODE (param 1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param 2 the
  number) or SET_MODE, by ArduCopter's rules: AUTO needs a mission beyond home, and armed on the
  ground its first navigation item must be a take-off ("Auto: Missing Takeoff Cmd");
* arming as ArduCopter allows it: not in AUTO, RTL, LAND or BRAKE ("Arm: Mode not armable"),
  disarming in the air only in STABILIZE or forced (21196); refusals are MAV_RESULT_FAILED;
* GUIDED_NOGPS and GUIDED's attitude targets: unlike PX4's Offboard they need no setpoint
  stream first; until the first target, and again when targets stop for GUID_TIMEOUT s, the
  vehicle holds a level attitude at the thrust that carries the weight (ArduCopter: level, zero
  climb rate). A target whose thrust is ignored, or whose body rates are given only in part, is
  refused and the vehicle holds (ArduCopter's "input not valid, stop");
* parameter names where crp reads one: MOT_THST_HOVER (PX4: MPC_THR_HOVER), GUID_OPTIONS and
  GUID_TIMEOUT. SET_ATTITUDE_TARGET's thrust is always read as thrust, which is ArduCopter's
  behaviour with GUID_OPTIONS bit 3 set; GUID_OPTIONS reads 8 and is read-only.

The personality keeps the ArduCopter mode number and follows the vehicle's own mode changes
(``Commander.on_mode_change``): a take-off inside GUIDED or LOITER, GUIDED's attitude control,
a mission finished or cleared in AUTO stay in their ArduCopter mode. The interface is
``sitl.server.px4.Px4Personality``'s, plus the hooks PX4 does not need (``attach``,
``change_mode``, ``command_handler``, ``attitude_target``, ``position_target``,
``mission_item``, ``setpoint_lost``, ``adapt_params``).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from crp_onboard.vehicle_state import ARDUCOPTER_MODES, ARDUCOPTER_NUMBERS
from sitl.rotations import euler_from_quat, quat_from_euler
from sitl.server import ardupilot_guided as guided
from sitl.server import ardupilot_params
from sitl.server.commander import ACCEPTED, FAILED, Commander, OffboardSetpoint
from sitl.server.navigator import NAV_COMMANDS, NAV_TAKEOFF
from sitl.server.parameters import Param
from sitl.server.px4 import Mode

N = ARDUCOPTER_NUMBERS
STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, LAND = (N[k] for k in (
    "STABILIZE", "ALT_HOLD", "AUTO", "GUIDED", "LOITER", "RTL", "LAND"))  # fmt: skip
POSHOLD, BRAKE, GUIDED_NOGPS = N["POSHOLD"], N["BRAKE"], N["GUIDED_NOGPS"]
# the vehicle's mode that flies each ArduCopter mode (without sticks: LOITER, POSHOLD and BRAKE
# all hold a position; GUIDED holds, or flies its targets)
FLOWN = {STABILIZE: Mode.STABILIZED, ALT_HOLD: Mode.ALTCTL, LOITER: Mode.POSCTL,
         POSHOLD: Mode.POSCTL, BRAKE: Mode.POSCTL, GUIDED: Mode.HOLD, GUIDED_NOGPS: Mode.OFFBOARD,
         AUTO: Mode.MISSION, RTL: Mode.RTL, LAND: Mode.LAND}  # fmt: skip
# the vehicle's modes each ArduCopter mode passes through (a take-off, GUIDED's attitude
# targets, a mission cleared or finished in AUTO)
_WITHIN = {ALT_HOLD: {Mode.ALTCTL, Mode.TAKEOFF}, LOITER: {Mode.POSCTL, Mode.TAKEOFF},
           POSHOLD: {Mode.POSCTL, Mode.TAKEOFF}, GUIDED: {Mode.HOLD, Mode.TAKEOFF, Mode.OFFBOARD},
           AUTO: {Mode.MISSION, Mode.HOLD}}  # fmt: skip
# the ArduCopter mode of a mode the vehicle changed to on its own
_DEFAULT = {Mode.STABILIZED: STABILIZE, Mode.ALTCTL: ALT_HOLD, Mode.POSCTL: LOITER,
            Mode.HOLD: GUIDED, Mode.TAKEOFF: GUIDED, Mode.MISSION: AUTO, Mode.RTL: RTL,
            Mode.LAND: LAND, Mode.OFFBOARD: GUIDED_NOGPS}  # fmt: skip
# ArduCopter's allows_arming(): not in AUTO (AUTO_OPTIONS 0), RTL, LAND or BRAKE
NOT_ARMABLE = frozenset({AUTO, RTL, LAND, BRAKE})
# base_mode's GUIDED_ENABLED, as ArduCopter sets it
_GUIDED_FLAG = frozenset({AUTO, RTL, LOITER, GUIDED, POSHOLD, BRAKE})
FORCE = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param 2: without the checks


class ArduCopter:
    name = "ardupilot"
    autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    def __init__(self):
        self.number = LOITER  # the ArduCopter mode (the vehicle starts holding its position)
        self._cmd: Commander | None = None

    def attach(self, cmd: Commander) -> None:
        """Follow the vehicle's own mode changes (a take-off completed, a lost stream …)."""

        def changed(old: Mode, new: Mode) -> None:
            if new in _WITHIN.get(self.number, {FLOWN.get(self.number)}):
                return
            if not cmd.armed and new == Mode.POSCTL:  # disarmed after landing: stays in its mode
                return
            self.number = _DEFAULT[new]

        cmd.on_mode_change = changed
        cmd.mission_first = 1  # item 0 is home
        self._cmd = cmd

    def shown(self, mode: Mode) -> int:
        """The ArduCopter mode number of the vehicle's ``mode``: the one it is in, if that is the
        vehicle's present mode, else the one that mode flies for."""
        if self._cmd is not None and mode == self._cmd.mode:
            return self.number
        return _DEFAULT[mode]

    def heartbeat(self, mode: Mode, armed: bool) -> tuple[int, int]:
        number = self.shown(mode)
        base = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
                | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)  # fmt: skip
        if number in _GUIDED_FLAG:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return base, number

    def mode_from_command(self, base_mode: int, custom: int, sub: int) -> Mode | None:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return FLOWN.get(custom)

    def mode_name(self, mode: Mode) -> str:
        return ARDUCOPTER_MODES[self.shown(mode)]

    # ----- mode changes and arming, by ArduCopter's rules ------------------------------------
    def change_mode(self, server, base: int, custom: int, sub: int) -> int:
        """DO_SET_MODE / SET_MODE to ArduCopter mode ``custom``: a MAV_RESULT (FAILED, with a
        STATUSTEXT, where ArduCopter's set_mode() fails)."""
        cmd, t = server.cmd, server.sim.t
        name = ARDUCOPTER_MODES.get(custom, f"mode {custom}")
        if base < 0 or not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or custom not in FLOWN:
            server.statustext(4, f"Mode change to {name} failed: not a mode this SITL flies")
            return FAILED
        problem = self._refusal(server, custom)
        if problem is not None:
            server.statustext(4, f"Mode change to {name} failed: {problem}")
            return FAILED
        before = self.number
        self.number = custom
        result = self._enter(server, custom, t)
        if result != ACCEPTED:
            self.number = before
        elif custom != before:
            cmd.say(6, f"Mode {name}")
        return result

    def _refusal(self, server, number: int) -> str | None:
        cmd, mission = server.cmd, server.mission
        if number == AUTO:
            if len(mission.items) < 2:  # item 0 is home
                return "no mission (item 0 is home)"
            first = next((it for it in mission.items[1:] if it.command in NAV_COMMANDS), None)
            if cmd.armed and cmd.landed and (first is None or first.command != NAV_TAKEOFF):
                return "Auto: Missing Takeoff Cmd"
        return None

    def _enter(self, server, number: int, t: float) -> int:
        cmd = server.cmd
        mode = FLOWN[number]
        if mode == Mode.OFFBOARD:
            if cmd.mode != Mode.OFFBOARD and not cmd.offboard_fresh(t):
                self._hold_level(cmd, t)
            cmd.set_mode(Mode.OFFBOARD)
            return ACCEPTED
        if number == AUTO:
            server.mission.current = max(server.mission.current, 1)  # item 0 is home
            return cmd.start_mission()
        if number in (RTL, LAND) and (cmd.landed or not cmd.armed):
            cmd.set_mode(mode)  # on the ground: the mode, nothing to fly
            return ACCEPTED
        if mode == cmd.mode and mode in (Mode.POSCTL, Mode.HOLD):
            cmd.set_mode(mode)
            cmd._capture_hold()  # LOITER ⇄ POSHOLD ⇄ BRAKE: hold where it is now
            return ACCEPTED
        return cmd.request_mode(mode, t)

    def request_mode(self, cmd: Commander, mode: Mode, t: float) -> int:
        """The vehicle's ``mode`` asked for by something other than a mode number (GUIDED for
        DO_REPOSITION's change-mode flag)."""
        self.number = _DEFAULT[mode]
        return cmd.request_mode(mode, t) if mode != Mode.HOLD else (cmd.set_mode(mode) or ACCEPTED)

    def _arm(self, server, msg, p):
        cmd = server.cmd
        force = abs(p[1] - FORCE) < 0.5
        if p[0] > 0.5:
            if cmd.armed:
                return ACCEPTED, None
            if self.number in NOT_ARMABLE and not force:
                server.statustext(4, "Arm: Mode not armable")
                return FAILED, None
            return cmd.arm(True), None
        if cmd.armed and not cmd.landed and not force and self.number != STABILIZE:
            server.statustext(4, "Disarm: not landed")
            return FAILED, None
        return cmd.arm(False, force=True), None

    # ----- attitude targets -------------------------------------------------------------------
    def attitude_target(self, server, msg) -> None:
        """SET_ATTITUDE_TARGET in GUIDED or GUIDED_NOGPS (elsewhere ignored, as ArduCopter):
        thrust must be given and the body rates all or none, else it stops (holds)."""
        cmd = server.cmd
        if self.number not in (GUIDED, GUIDED_NOGPS):
            return
        m = int(msg.type_mask)
        rates = [bool(m & b) for b in (1, 2, 4)]
        if m & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE or (any(rates) and not all(rates)):
            server.dropped["attitude target refused (thrust ignored or rates partly)"] += 1
            if self.number == GUIDED:
                cmd.guided_target(None)
            else:
                self._hold_level(cmd, server.sim.t)
            return
        server.setpoints.attitude_target(msg)
        if self.number == GUIDED and cmd.mode != Mode.OFFBOARD and not cmd.landed:
            cmd.set_mode(Mode.OFFBOARD)  # GUIDED's angle control

    # ----- GUIDED (sitl.server.ardupilot_guided) --------------------------------------------
    def in_guided(self, cmd: Commander) -> bool:
        """ArduCopter's GUIDED (its take-off included), where position targets are flown."""
        return self.number == GUIDED

    def mode_number(self, cmd: Commander) -> int:
        """The ArduCopter mode number the vehicle is in."""
        return self.number

    def position_target(self, server, msg) -> None:
        guided.position_target(server, msg, self.in_guided(server.cmd))

    def mission_item(self, server, msg) -> bool:
        return guided.mission_item(server, msg, self.in_guided(server.cmd))

    def command_handler(self, command: int):
        """The commands ArduCopter reads otherwise than PX4: (server, msg, params) → (result,
        reply); None: the common handler."""
        return self._commands.get(command)

    def _takeoff(self, server, msg, p):
        return guided.takeoff(server, msg, p, self.mode_number(server.cmd))

    def _mission_start(self, server, msg, p):
        """MAV_CMD_MISSION_START: ArduCopter switches to AUTO (its params are not read)."""
        return self.change_mode(server, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO, 0), None

    def _loiter(self, server, msg, p):
        """MAV_CMD_NAV_LOITER_UNLIM: ArduCopter switches to LOITER."""
        return self.change_mode(server, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER, 0), None

    def _reposition(self, server, msg, p):
        cmd = server.cmd

        def to_guided() -> int:
            return self.request_mode(cmd, Mode.HOLD, server.sim.t)

        return guided.reposition(server, msg, p, self.in_guided(cmd), to_guided)

    @property
    def _commands(self):
        return {mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm,
                mavlink.MAV_CMD_MISSION_START: self._mission_start,
                mavlink.MAV_CMD_NAV_LOITER_UNLIM: self._loiter,
                mavlink.MAV_CMD_NAV_TAKEOFF: self._takeoff,
                mavlink.MAV_CMD_DO_REPOSITION: self._reposition}  # fmt: skip

    def takeoff_altitude(self, param7: float, home_amsl: float) -> float:
        """MAV_CMD_NAV_TAKEOFF's param 7: ArduCopter reads it as m above home (PX4: AMSL)."""
        return param7 if math.isfinite(param7) else math.nan

    def setpoint_lost(self, cmd: Commander) -> None:
        # ArduCopter stays in GUIDED_NOGPS: level, holding its climb rate at zero
        self._hold_level(cmd, cmd.sim.t)

    @staticmethod
    def _hold_level(cmd: Commander, t: float) -> None:
        yaw = euler_from_quat(cmd.sim.y[6:10])[2]
        cmd.offboard = OffboardSetpoint(
            kind="attitude", t=t, q=np.asarray(quat_from_euler(0.0, 0.0, yaw)), thrust=None
        )

    def adapt_params(self, table: dict[str, Param], cmd: Commander, server=None) -> None:
        """ArduCopter's names, units and C-cast encoding (sitl.server.ardupilot_params)."""
        ardupilot_params.adapt(table, cmd, server)
