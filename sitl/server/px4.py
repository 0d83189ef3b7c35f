"""PX4's flight-mode encoding in HEARTBEAT, as PX4 and QGroundControl read it.

PX4 puts its mode in ``custom_mode`` as ``main_mode << 16 | sub_mode << 24`` (px4_custom_mode.h)
and sets MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in ``base_mode``, with SAFETY_ARMED when armed and the
STABILIZE/GUIDED/AUTO flags that describe the mode.
"""

from __future__ import annotations

from enum import Enum

# main modes
MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STABILIZED = 1, 2, 3, 4, 5, 6, 7
# AUTO sub modes
AUTO_READY, AUTO_TAKEOFF, AUTO_LOITER, AUTO_MISSION, AUTO_RTL, AUTO_LAND = 1, 2, 3, 4, 5, 6

# MAV_MODE_FLAG bits (common.xml)
FLAG_CUSTOM_MODE_ENABLED = 1
FLAG_AUTO_ENABLED = 4
FLAG_GUIDED_ENABLED = 8
FLAG_STABILIZE_ENABLED = 16
FLAG_MANUAL_INPUT_ENABLED = 64
FLAG_SAFETY_ARMED = 128


class Mode(Enum):
    """The flight modes this SITL flies, with PX4's (main, sub) mode numbers."""

    ALTCTL = (ALTCTL, 0)  # attitude held at a setpoint, altitude held (§3.1.2)
    POSCTL = (POSCTL, 0)  # position hold (Mellinger–Kumar)
    TAKEOFF = (AUTO, AUTO_TAKEOFF)
    HOLD = (AUTO, AUTO_LOITER)
    LAND = (AUTO, AUTO_LAND)
    OFFBOARD = (OFFBOARD, 0)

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

    def base_mode(self, armed: bool) -> int:
        flags = FLAG_CUSTOM_MODE_ENABLED | FLAG_STABILIZE_ENABLED
        if self in (Mode.ALTCTL, Mode.POSCTL):
            flags |= FLAG_MANUAL_INPUT_ENABLED
        if self in (Mode.POSCTL, Mode.TAKEOFF, Mode.HOLD, Mode.LAND, Mode.OFFBOARD):
            flags |= FLAG_GUIDED_ENABLED
        if self in (Mode.TAKEOFF, Mode.HOLD, Mode.LAND):
            flags |= FLAG_AUTO_ENABLED
        if armed:
            flags |= FLAG_SAFETY_ARMED
        return flags

    @property
    def label(self) -> str:
        return {
            Mode.ALTCTL: "Altitude",
            Mode.POSCTL: "Position",
            Mode.TAKEOFF: "Takeoff",
            Mode.HOLD: "Hold",
            Mode.LAND: "Land",
            Mode.OFFBOARD: "Offboard",
        }[self]
