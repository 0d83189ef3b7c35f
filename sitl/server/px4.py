"""PX4's side of the SITL: its flight-mode encoding and how its commands read (a personality).

PX4 puts its mode in ``custom_mode`` as ``main_mode << 16 | sub_mode << 24`` (px4_custom_mode.h)
and sets MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in ``base_mode``, with SAFETY_ARMED when armed and the
STABILIZE/GUIDED/AUTO flags that describe the mode.

A *personality* is what differs between autopilots on the wire while the vehicle, its modes and
controllers stay the same: the HEARTBEAT's autopilot and mode numbers, how MAV_CMD_DO_SET_MODE
names a mode, and how a command's altitude is meant. :class:`Px4Personality` is PX4's; the
server asks its personality and nothing else for these (a second autopilot plugs in as another
object with the same methods).
"""

from __future__ import annotations

import math
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

# main modes
MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STABILIZED = 1, 2, 3, 4, 5, 6, 7
# AUTO sub modes
AUTO_READY, AUTO_TAKEOFF, AUTO_LOITER, AUTO_MISSION, AUTO_RTL, AUTO_LAND = 1, 2, 3, 4, 5, 6

# MAV_MODE_FLAG bits (common.xml)
FLAG_CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
FLAG_AUTO_ENABLED = mavlink.MAV_MODE_FLAG_AUTO_ENABLED
FLAG_GUIDED_ENABLED = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
FLAG_STABILIZE_ENABLED = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
FLAG_MANUAL_INPUT_ENABLED = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
FLAG_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED

MAV_AUTOPILOT_PX4 = mavlink.MAV_AUTOPILOT_PX4


class Mode(Enum):
    """The flight modes this SITL flies, with PX4's (main, sub) mode numbers."""

    ALTCTL = (ALTCTL, 0)  # attitude held at a setpoint, altitude held (§3.1.2)
    POSCTL = (POSCTL, 0)  # position hold (Mellinger–Kumar)
    TAKEOFF = (AUTO, AUTO_TAKEOFF)
    HOLD = (AUTO, AUTO_LOITER)  # also where DO_REPOSITION flies to its point
    MISSION = (AUTO, AUTO_MISSION)
    RTL = (AUTO, AUTO_RTL)
    LAND = (AUTO, AUTO_LAND)
    OFFBOARD = (OFFBOARD, 0)
    # attitude from the sticks (level, with none), thrust the pilot's: ArduCopter's STABILIZE.
    # PX4's Stabilized needs manual control, which this SITL has not, so PX4 refuses it.
    STABILIZED = (STABILIZED, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @staticmethod
    def from_custom(main: int, sub: int) -> Mode | None:
        """The mode for PX4's (main, sub) numbers; the sub mode matters only for AUTO."""
        for m in Mode:
            m_main, m_sub = m.value
            if m_main == main and (m_main != AUTO or m_sub == sub):
                return m
        return None

    @property
    def is_auto(self) -> bool:
        return self.value[0] == AUTO

    def base_mode(self, armed: bool) -> int:
        flags = FLAG_CUSTOM_MODE_ENABLED | FLAG_STABILIZE_ENABLED
        if self in (Mode.ALTCTL, Mode.POSCTL, Mode.STABILIZED):
            flags |= FLAG_MANUAL_INPUT_ENABLED
        if self not in (Mode.ALTCTL, Mode.STABILIZED):
            flags |= FLAG_GUIDED_ENABLED
        if self.is_auto:
            flags |= FLAG_AUTO_ENABLED
        if armed:
            flags |= FLAG_SAFETY_ARMED
        return flags

    @property
    def label(self) -> str:
        """PX4's name of the mode, as QGroundControl shows it."""
        return {
            Mode.ALTCTL: "Altitude",
            Mode.POSCTL: "Position",
            Mode.TAKEOFF: "Takeoff",
            Mode.HOLD: "Hold",
            Mode.MISSION: "Mission",
            Mode.RTL: "Return",
            Mode.LAND: "Land",
            Mode.OFFBOARD: "Offboard",
            Mode.STABILIZED: "Stabilized",
        }[self]


class Px4Personality:
    """PX4 on the wire (see the module docstring). The method names are those of the
    personality interface the ArduCopter personality (sitl.server.ardupilot) implements."""

    name = "px4"
    autopilot = MAV_AUTOPILOT_PX4

    def heartbeat(self, mode: Mode, armed: bool) -> tuple[int, int]:
        """(base_mode, custom_mode) of HEARTBEAT."""
        return mode.base_mode(armed), mode.custom_mode

    def mode_from_command(self, base_mode: int, custom: int, sub: int) -> Mode | None:
        """The mode MAV_CMD_DO_SET_MODE (params 1–3) asks for, None if not one of ours."""
        if not base_mode & FLAG_CUSTOM_MODE_ENABLED:
            return None
        mode = Mode.from_custom(custom, sub)
        return None if mode is Mode.STABILIZED else mode  # (no manual control here)

    def mode_name(self, mode: Mode) -> str:
        return mode.label

    def request_mode(self, cmd, mode: Mode, t: float) -> int:
        """Switch the commander to ``mode`` at simulated time ``t`` (s); a MAV_RESULT."""
        return cmd.request_mode(mode, t)

    def takeoff_altitude(self, param7: float, home_amsl: float) -> float:
        """MAV_CMD_NAV_TAKEOFF's param 7 as m above home: PX4 reads it AMSL; NaN: its default
        (MIS_TAKEOFF_ALT). (ArduCopter reads it relative to home.)"""
        return param7 - home_amsl if math.isfinite(param7) else math.nan


PX4 = Px4Personality()
