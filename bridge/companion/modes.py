"""The mode handshake: asking the autopilot to take or hand back control, until it accepts.

The pipeline says which mode it wants (``offboard`` at detection; ``hold`` or ``position`` at
the end of a recovery); this sends MAV_CMD_DO_SET_MODE in the autopilot's own numbers and
repeats it every ``MODE_RETRY_US`` until a COMMAND_ACK says MAV_RESULT_ACCEPTED:

* PX4: custom main/sub mode (px4_custom_mode.h): Offboard (6, 0), Position (3, 0), Hold (4, 3);
* ArduCopter: GUIDED_NOGPS (20) to take control, then the mode flown before the takeover (or
  the configured fallback, ``VehicleState.handback_custom_mode``).
"""

from __future__ import annotations

from collections import Counter

from pymavlink.dialects.v20 import common as mavlink

from crp_onboard.vehicle_state import ARDUCOPTER_NUMBERS, Autopilot, VehicleState

PX4_MAIN = {"offboard": (6, 0), "position": (3, 0), "hold": (4, 3)}  # PX4 (main, sub) modes
MODE_RETRY_US = 50_000  # repeat an unacknowledged or rejected mode request after 50 ms
_GUIDED_NOGPS = ARDUCOPTER_NUMBERS["GUIDED_NOGPS"]


class ModeHandshake:
    """The mode asked for, whether the autopilot has accepted it, and when it was last asked."""

    def __init__(self, mav, vehicle: VehicleState, counts: Counter):
        self.mav = mav
        self.vehicle = vehicle
        self.counts = counts  # the timeline's counters: requests and acks by mode
        self.wanted: str | None = None
        self.accepted = True
        self._asked_usec = 0
        self.prior_mode: int | None = None  # ArduCopter: the custom mode flown before takeover

    def request(self, mode: str, t_usec: int):
        """The pipeline asks for ``mode`` now → the command to send."""
        v = self.vehicle
        # a takeover while GUIDED_NOGPS (a second collision) keeps the mode flown before
        ardupilot = v.autopilot is Autopilot.ARDUPILOT
        if mode == "offboard" and ardupilot and v.custom_mode != _GUIDED_NOGPS:
            self.prior_mode = v.custom_mode
        self.wanted, self.accepted = mode, False
        return self._command(t_usec)

    def retry(self, t_usec: int) -> list:
        """The repeated request, while the wanted mode is unacknowledged or was rejected."""
        due = t_usec - self._asked_usec >= MODE_RETRY_US
        if self.wanted is not None and not self.accepted and due:
            return [self._command(t_usec)]
        return []

    def ack(self, msg) -> None:
        """A COMMAND_ACK from the autopilot."""
        if msg.command == mavlink.MAV_CMD_DO_SET_MODE and self.wanted is not None:
            self.accepted = msg.result == mavlink.MAV_RESULT_ACCEPTED
            self.counts[f"mode {self.wanted} ack {msg.result}"] += 1

    def _command(self, t_usec: int):
        self._asked_usec = t_usec
        self.counts[f"mode {self.wanted} requests"] += 1
        sysid, comp = self.vehicle.target
        custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.vehicle.autopilot is Autopilot.ARDUPILOT:
            if self.wanted == "offboard":
                number = _GUIDED_NOGPS
            else:
                number = self.vehicle.handback_custom_mode(self.prior_mode)
            return self.mav.command_long_encode(sysid, comp, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                                custom, number, 0, 0, 0, 0, 0)  # fmt: skip
        main, sub = PX4_MAIN[self.wanted]
        return self.mav.command_long_encode(sysid, comp, mavlink.MAV_CMD_DO_SET_MODE, 0, custom,
                                            main, sub, 0, 0, 0, 0)  # fmt: skip
