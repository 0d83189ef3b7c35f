"""MAVLink's command protocol as PX4 answers it: COMMAND_LONG and COMMAND_INT (and the older
SET_MODE), each answered by exactly one COMMAND_ACK (MAV_RESULT), never by silence, then the
message a command asked for, if any (REQUEST_MESSAGE, GET_MESSAGE_INTERVAL, …).

One handler per MAV_CMD (the table :data:`CommandProtocol.HANDLERS`); the commander does what
the command asks, and the personality (PX4 or ArduCopter) reads its mode numbers and altitudes.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.server import telemetry
from sitl.server.commander import ACCEPTED, DENIED, FAILED, UNSUPPORTED
from sitl.server.px4 import Mode

FORCE_ARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: arm/disarm whatever the checks
_RELATIVE_FRAMES = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)  # fmt: skip
_REQUESTED = {mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: "AUTOPILOT_VERSION",
              mavlink.MAV_CMD_GET_HOME_POSITION: "HOME_POSITION"}  # fmt: skip


def _finite_int(x: float, default: int = -1) -> int:
    return int(x) if math.isfinite(x) else default


class CommandProtocol:
    """Commands of one SITL server (its commander, mission, stream rates and personality)."""

    def __init__(self, server):
        self.s = server

    def command(self, msg) -> None:
        """COMMAND_LONG or COMMAND_INT (x, y, z in place of param5..7)."""
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            p += [msg.x, msg.y, msg.z]
        else:
            p += [msg.param5, msg.param6, msg.param7]
        s = self.s
        own = getattr(s.personality, "command_handler", None)
        special = own(msg.command) if own is not None else None  # the autopilot's own reading
        handler = self.HANDLERS.get(msg.command)
        try:
            if special is not None:
                result, reply = special(s, msg, p)
            else:
                result, reply = (UNSUPPORTED, None) if handler is None else handler(self, msg, p)
        except Exception as exc:  # a bug: still one answer, and counted in the server's faults
            s._fault(f"command {msg.command}", exc)
            result, reply = FAILED, None
        s.send(s.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                        msg.get_srcComponent()))  # fmt: skip
        if reply is not None:
            s.send(reply)
        s.flush_messages()

    def set_mode(self, msg) -> None:
        """SET_MODE (deprecated by DO_SET_MODE, still what many tools send to ArduPilot),
        answered, as ArduPilot does, by a COMMAND_ACK naming the message id."""
        s = self.s
        result = self._change_mode(int(msg.base_mode), int(msg.custom_mode), 0)
        s.send(s.mav.command_ack_encode(mavlink.MAVLINK_MSG_ID_SET_MODE, result, 0, 0,
                                        msg.get_srcSystem(), msg.get_srcComponent()))  # fmt: skip
        s.flush_messages()

    # ----- one method per MAV_CMD: (msg, params 1..7) → (MAV_RESULT, reply or None) ---------
    def _arm(self, msg, p):
        return self.s.cmd.arm(p[0] > 0.5, force=abs(p[1] - FORCE_ARM_MAGIC) < 0.5), None

    def _takeoff(self, msg, p):
        s = self.s
        return s.cmd.takeoff(s.personality.takeoff_altitude(p[6], telemetry.HOME_ALT),
                             s.sim.t), None  # fmt: skip

    def _land(self, msg, p):
        return self.s.cmd.land(), None

    def _return(self, msg, p):
        return self.s.cmd.return_to_launch(), None

    def _loiter(self, msg, p):
        return self.s.cmd.request_mode(Mode.HOLD, self.s.sim.t), None

    def _do_set_mode(self, msg, p):
        base, main, sub = (_finite_int(x) for x in p[:3])
        if (base < 0 or main < 0) and not hasattr(self.s.personality, "change_mode"):
            self.s.statustext(4, f"Mode refused: {main}/{sub} is not a mode here")
            return DENIED, None
        return self._change_mode(base, main, sub), None

    def _reposition(self, msg, p):
        """DO_REPOSITION's target in m NED: COMMAND_INT's x/y degE7 (COMMAND_LONG's degrees),
        z m in its frame (global: AMSL; relative: above home); NaN or 0/0 stays put."""
        s = self.s
        if msg.get_type() == "COMMAND_INT":
            frame, lat, lon = msg.frame, msg.x * 1e-7, msg.y * 1e-7
            here = msg.x == 0 and msg.y == 0
        else:
            frame, lat, lon = 0, p[4], p[5]
            here = not (math.isfinite(lat) and math.isfinite(lon))
        target = np.full(3, math.nan)
        if not here:
            target[0], target[1] = telemetry.geodetic_to_ne(lat, lon)
        if math.isfinite(p[6]):
            relative = frame in _RELATIVE_FRAMES
            target[2] = s.cmd.home[2] - p[6] if relative else telemetry.HOME_ALT - p[6]
        if np.any(np.abs(np.nan_to_num(target)) > 1e5):
            s.statustext(4, "Reposition refused: the point is over 100 km away")
            return DENIED, None
        yaw = math.radians(p[3]) if math.isfinite(p[3]) else math.nan
        return s.cmd.reposition(target, p[0], yaw), None

    def _change_speed(self, msg, p):
        return self.s.cmd.change_speed(p[0], p[1]), None

    def _mission_start(self, msg, p):
        mission = self.s.mission
        if mission.items and 0 <= _finite_int(p[0]) < len(mission.items):
            mission.current = int(p[0])
        return self.s.cmd.start_mission(), None

    def _pause_continue(self, msg, p):
        """QGroundControl's pause: 0 Hold (in a mission), 1 resume from the current item."""
        cmd = self.s.cmd
        if _finite_int(p[0]) == 0:
            return (cmd.request_mode(Mode.HOLD, self.s.sim.t) if cmd.mode == Mode.MISSION
                    else DENIED), None  # fmt: skip
        return cmd.start_mission(), None

    def _set_mission_current(self, msg, p):
        s = self.s
        seq = _finite_int(p[0])
        if not 0 <= seq < len(s.mission.items):
            return DENIED, None
        s.mission.current = seq
        s.mission.version += 1
        return ACCEPTED, telemetry.build(s.mav, "MISSION_CURRENT", s)

    def _land_start(self, msg, p):
        s = self.s
        starts = [it.seq for it in s.mission.items if it.command == mavlink.MAV_CMD_DO_LAND_START]
        if not starts:
            s.statustext(4, "Landing sequence refused: the mission has no DO_LAND_START")
            return DENIED, None
        s.mission.current = starts[0]
        s.mission.version += 1
        return s.cmd.start_mission(), None

    def _set_interval(self, msg, p):
        """MAV_CMD_SET_MESSAGE_INTERVAL, for the link it came on only (as PX4)."""
        if not math.isfinite(p[0]) or not 0 <= p[0] < 2**24:
            problem = f"message id {p[0]} is not a message id"
        elif int(p[0]) == mavlink.MAVLINK_MSG_ID_HEARTBEAT and p[1] < 0:
            # a link without HEARTBEAT loses the vehicle (and a link may serve several clients)
            problem = "HEARTBEAT cannot be stopped"
        else:
            problem = self.s.rates_of(self.s.rx_link, own=True).set_interval(p[0], p[1])
        if problem is not None:
            self.s.statustext(4, f"Message interval refused: {problem}")
        return (ACCEPTED if problem is None else DENIED), None

    def _get_interval(self, msg, p):
        s = self.s
        msg_id = _finite_int(p[0])
        return ACCEPTED, s.mav.message_interval_encode(msg_id & 0xFFFF,
                                                       s.rates_of(s.rx_link).interval_us(
                                                           msg_id))  # fmt: skip

    def _request_message(self, msg, p):
        """REQUEST_MESSAGE (param1 the id), REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION."""
        s = self.s
        cls = s.dialect.mavlink_map.get(_finite_int(p[0]))
        name = _REQUESTED.get(msg.command) or (cls.msgname if cls is not None else None)
        reply = telemetry.build(s.mav, name, s) if name else None
        return (ACCEPTED if reply is not None else DENIED), reply

    def _change_mode(self, base: int, custom: int, sub: int) -> int:
        """A mode change in the personality's numbers; a MAV_RESULT."""
        s = self.s
        own = getattr(s.personality, "change_mode", None)
        if own is not None:  # the autopilot's own mode numbers and rules (ArduCopter)
            return own(s, base, custom, sub)
        mode = s.personality.mode_from_command(base, custom, sub)
        if mode is None:
            s.statustext(4, f"Mode refused: {custom}/{sub} is not a mode here")
            return DENIED
        return s.personality.request_mode(s.cmd, mode, s.sim.t)

    HANDLERS: ClassVar[dict] = {
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _arm,
        mavlink.MAV_CMD_NAV_TAKEOFF: _takeoff,
        mavlink.MAV_CMD_NAV_LAND: _land,
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: _return,
        mavlink.MAV_CMD_NAV_LOITER_UNLIM: _loiter,
        mavlink.MAV_CMD_DO_SET_MODE: _do_set_mode,
        mavlink.MAV_CMD_DO_REPOSITION: _reposition,
        mavlink.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
        mavlink.MAV_CMD_MISSION_START: _mission_start,
        mavlink.MAV_CMD_DO_PAUSE_CONTINUE: _pause_continue,
        mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
        mavlink.MAV_CMD_DO_LAND_START: _land_start,
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: _set_interval,
        mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: _get_interval,
        mavlink.MAV_CMD_REQUEST_MESSAGE: _request_message,
        mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _request_message,
        mavlink.MAV_CMD_GET_HOME_POSITION: _request_message,
    }
