"""The ArduCopter personality of the SITL (``crp sitl --autopilot ardupilot``).

What a companion, MAVProxy or Mission Planner sees of ArduCopter, over the same vehicle:

* HEARTBEAT with MAV_AUTOPILOT_ARDUPILOTMEGA and ArduCopter's flight-mode numbers in
  ``custom_mode`` (``crp_onboard.vehicle_state.ARDUCOPTER_MODES``, from ArduPilot's docs);
* mode changes by MAV_CMD_DO_SET_MODE (param 1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param 2 the
  mode number) or the SET_MODE message, as MAVProxy's ``mode LOITER`` sends them;
* GUIDED_NOGPS flies SET_ATTITUDE_TARGET (attitude or body rates, with thrust). Unlike PX4's
  Offboard it can be entered without a setpoint stream; until the first target, and again when
  targets stop for GUID_TIMEOUT s, it holds a level attitude at the thrust that carries the
  weight (ArduCopter: level, zero climb rate), staying in GUIDED_NOGPS;
* parameter names where crp reads one: MOT_THST_HOVER (PX4: MPC_THR_HOVER), GUID_OPTIONS and
  GUID_TIMEOUT.

The modes this vehicle flies, in ArduCopter's terms: ALT_HOLD (attitude from the scenario,
altitude held), LOITER (position hold), GUIDED (holds where it was entered; take-off with
MAV_CMD_NAV_TAKEOFF, its altitude relative to home), AUTO (the mission), RTL, LAND and
GUIDED_NOGPS. Other ArduCopter modes are refused with a STATUSTEXT. The interface is
``sitl.server.px4.Px4Personality``'s, plus two hooks PX4 does not need (``setpoint_lost``,
``adapt_params``). GUIDED_NOGPS here always reads SET_ATTITUDE_TARGET's thrust as thrust, which is
ArduCopter's behaviour with GUID_OPTIONS bit 3 set; GUID_OPTIONS reads 8 and is read-only.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from crp_onboard.vehicle_state import ARDUCOPTER_MODES, ARDUCOPTER_NUMBERS
from sitl.rotations import euler_from_quat, quat_from_euler
from sitl.server import ardupilot_guided as guided
from sitl.server.commander import ACCEPTED, Commander, OffboardSetpoint
from sitl.server.parameters import REAL32, Param
from sitl.server.px4 import Mode

# the vehicle's modes as ArduCopter numbers them (take-off is flown in GUIDED)
_NUMBER = {
    Mode.ALTCTL: ARDUCOPTER_NUMBERS["ALT_HOLD"],
    Mode.POSCTL: ARDUCOPTER_NUMBERS["LOITER"],
    Mode.HOLD: ARDUCOPTER_NUMBERS["GUIDED"],
    Mode.TAKEOFF: ARDUCOPTER_NUMBERS["GUIDED"],
    Mode.MISSION: ARDUCOPTER_NUMBERS["AUTO"],
    Mode.RTL: ARDUCOPTER_NUMBERS["RTL"],
    Mode.LAND: ARDUCOPTER_NUMBERS["LAND"],
    Mode.OFFBOARD: ARDUCOPTER_NUMBERS["GUIDED_NOGPS"],
}
_MODE = {n: m for m, n in _NUMBER.items() if m is not Mode.TAKEOFF}
_GUIDED = (Mode.HOLD, Mode.TAKEOFF, Mode.OFFBOARD)
GUID_OPTIONS = 8  # bit 3: SET_ATTITUDE_TARGET's thrust is thrust (not a climb rate)


class ArduCopter:
    name = "ardupilot"
    autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    def heartbeat(self, mode: Mode, armed: bool) -> tuple[int, int]:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode in _GUIDED:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return base, _NUMBER[mode]

    def mode_from_command(self, base_mode: int, custom: int, sub: int) -> Mode | None:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return _MODE.get(custom)

    def mode_name(self, mode: Mode) -> str:
        return ARDUCOPTER_MODES[_NUMBER[mode]]

    def request_mode(self, cmd: Commander, mode: Mode, t: float) -> int:
        if mode == Mode.OFFBOARD:
            if cmd.mode != Mode.OFFBOARD:
                if not cmd.offboard_fresh(t):
                    self._hold_level(cmd, t)
                cmd.say(6, "Mode GUIDED_NOGPS")
            cmd.set_mode(Mode.OFFBOARD)
            return ACCEPTED
        before = cmd.mode
        result = cmd.request_mode(mode, t)  # (take-off, land, RTL and AUTO as the vehicle flies)
        if result == ACCEPTED and cmd.mode != before:
            cmd.say(6, f"Mode {self.mode_name(cmd.mode)}")
        return result

    # ----- GUIDED (sitl.server.ardupilot_guided) --------------------------------------------
    def in_guided(self, cmd: Commander) -> bool:
        """ArduCopter's GUIDED (its take-off included), where position targets are flown."""
        return cmd.mode in (Mode.HOLD, Mode.TAKEOFF)

    def mode_number(self, cmd: Commander) -> int:
        """The ArduCopter mode number the vehicle is in."""
        return _NUMBER[cmd.mode]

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

    def _reposition(self, server, msg, p):
        cmd = server.cmd

        def to_guided() -> int:
            return self.request_mode(cmd, Mode.HOLD, server.sim.t)

        return guided.reposition(server, msg, p, self.in_guided(cmd), to_guided)

    @property
    def _commands(self):
        return {mavlink.MAV_CMD_NAV_TAKEOFF: self._takeoff,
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

    def adapt_params(self, table: dict[str, Param], cmd: Commander) -> None:
        hover = table.pop("MPC_THR_HOVER")
        table["MOT_THST_HOVER"] = Param("MOT_THST_HOVER", hover.get, None, 0.125, 0.6875)
        table["GUID_OPTIONS"] = Param("GUID_OPTIONS", lambda: GUID_OPTIONS, None, 0, 255,
                                      kind=REAL32)  # fmt: skip

        def put_timeout(v):
            cmd.params["COM_OF_LOSS_T"] = v

        table["GUID_TIMEOUT"] = Param("GUID_TIMEOUT", lambda: cmd.params["COM_OF_LOSS_T"],
                                      put_timeout, 0.1, 5.0, unit="s")  # fmt: skip
        cmd.params["COM_OF_LOSS_T"] = 3.0  # GUID_TIMEOUT's default
