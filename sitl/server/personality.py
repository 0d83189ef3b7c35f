"""Which autopilot the SITL speaks as: its HEARTBEAT, its mode numbers, its mode-change rules.

The vehicle underneath is the same (``sitl.server.commander``: its modes are ``px4.Mode``); a
personality only translates at the MAVLink edge, so a companion, MAVProxy or MAVSDK sees the
autopilot it knows:

* :class:`Px4` (``crp sitl``, the default): MAV_AUTOPILOT_PX4, PX4's (main, sub) custom modes,
  Offboard only with a live setpoint stream, COM_OBL_RC_ACT on a lost stream;
* ``sitl.server.ardupilot.ArduCopter`` (``crp sitl --autopilot ardupilot``).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from sitl.server.commander import Commander
from sitl.server.parameters import Param
from sitl.server.px4 import Mode


class Personality:
    """The interface; :class:`Px4` is the reference implementation."""

    name = "px4"
    autopilot = mavlink.MAV_AUTOPILOT_PX4

    def heartbeat(self, mode: Mode, armed: bool) -> tuple[int, int]:
        """(base_mode, custom_mode) of HEARTBEAT."""
        raise NotImplementedError

    def mode_from_command(self, base_mode: int, custom: int, sub: int) -> Mode | None:
        """The mode MAV_CMD_DO_SET_MODE (params 1-3) or SET_MODE asks for, None if unknown."""
        raise NotImplementedError

    def mode_name(self, mode: Mode) -> str:
        raise NotImplementedError

    def request_mode(self, cmd: Commander, mode: Mode, t: float) -> int:
        """Switch ``cmd`` to ``mode`` at simulated time ``t`` (s); a MAV_RESULT."""
        return cmd.request_mode(mode, t)

    def setpoint_lost(self, cmd: Commander) -> None:
        """What the autopilot does when its external setpoint stream stops mid-flight."""
        cmd._offboard_lost()

    def adapt_params(self, table: dict[str, Param], cmd: Commander) -> None:
        """Rename or add the parameters this autopilot calls differently (in place)."""


class Px4(Personality):
    def heartbeat(self, mode: Mode, armed: bool) -> tuple[int, int]:
        return mode.base_mode(armed), mode.custom_mode

    def mode_from_command(self, base_mode: int, custom: int, sub: int) -> Mode | None:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return Mode.from_custom(custom, sub)

    def mode_name(self, mode: Mode) -> str:
        return mode.label


def personality(name: str) -> Personality:
    """``"px4"`` or ``"ardupilot"``."""
    if name == "px4":
        return Px4()
    if name == "ardupilot":
        from sitl.server.ardupilot import ArduCopter

        return ArduCopter()
    raise ValueError(f"autopilot {name!r}: allowed px4, ardupilot")
