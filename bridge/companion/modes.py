"""The mode handshake: asking the autopilot to take or hand back control, until it accepts.

The pipeline says which mode it wants (``offboard`` at detection; ``hold`` or ``position`` at
the end of a recovery); this sends MAV_CMD_DO_SET_MODE in the autopilot's own numbers and
repeats it every ``MODE_RETRY_US`` until a COMMAND_ACK says MAV_RESULT_ACCEPTED:

* PX4: custom main/sub mode (px4_custom_mode.h): Offboard (6, 0) to take control and for the
  hand-back's position setpoints; then Hold (4, 3) or Position (3, 0), Land (4, 6), Return
  (4, 5), or the mode flown before the takeover (``resume``);
* ArduCopter: GUIDED_NOGPS (20) to take control (attitude setpoints), GUIDED (4) for the
  hand-back's position targets; then the mode flown before the takeover unless it would fly back
  into the wall (``hold``: ``VehicleState.handback_custom_mode``), LAND (9), RTL (6), or the mode
  flown before whatever it was (``resume``).
"""

from __future__ import annotations

from collections import Counter

from pymavlink.dialects.v20 import common as mavlink

from crp_onboard.vehicle_state import ARDUCOPTER_NUMBERS, Autopilot, VehicleState

PX4_MAIN = {"offboard": (6, 0), "guided": (6, 0), "position": (3, 0), "hold": (4, 3),
            "land": (4, 6), "rtl": (4, 5)}  # PX4 (main, sub) modes  # fmt: skip
MODE_RETRY_US = 50_000  # repeat an unacknowledged or rejected mode request after 50 ms
_GUIDED_NOGPS = ARDUCOPTER_NUMBERS["GUIDED_NOGPS"]
_ARDU = {"offboard": _GUIDED_NOGPS, "guided": ARDUCOPTER_NUMBERS["GUIDED"],
         "land": ARDUCOPTER_NUMBERS["LAND"], "rtl": ARDUCOPTER_NUMBERS["RTL"]}  # fmt: skip
# the modes the process itself flies: a takeover from one keeps the mode flown before it
_OURS_ARDU = frozenset({_GUIDED_NOGPS, ARDUCOPTER_NUMBERS["GUIDED"]})
_PX4_OFFBOARD = 6


class ModeHandshake:
    """The mode asked for, whether the autopilot has accepted it, and when it was last asked."""

    def __init__(self, mav, vehicle: VehicleState, counts: Counter):
        self.mav = mav
        self.vehicle = vehicle
        self.counts = counts  # the timeline's counters: requests and acks by mode
        self.wanted: str | None = None
        self.accepted = True
        self._asked_usec = 0
        self.prior_mode: int | None = None  # the custom mode flown before the takeover

    def request(self, mode: str, t_usec: int):
        """The pipeline asks for ``mode`` now → the command to send."""
        v = self.vehicle
        # a takeover while in a mode of ours (a second collision, or one during the hand-back)
        # keeps the mode flown before
        if mode == "offboard" and not self._ours(v.custom_mode):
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
        prior = self.prior_mode
        if self.vehicle.autopilot is Autopilot.ARDUPILOT:
            if self.wanted in _ARDU:
                number = _ARDU[self.wanted]
            elif self.wanted == "resume" and prior is not None and not self._ours(prior):
                number = prior
            else:  # hold, position, or a resume with nothing to resume
                number = self.vehicle.handback_custom_mode(prior)
            return self.mav.command_long_encode(sysid, comp, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                                custom, number, 0, 0, 0, 0, 0)  # fmt: skip
        if self.wanted == "resume" and prior is not None and not self._ours(prior):
            main, sub = (prior >> 16) & 0xFF, (prior >> 24) & 0xFF
        else:
            main, sub = PX4_MAIN.get(self.wanted, PX4_MAIN["hold"])
        return self.mav.command_long_encode(sysid, comp, mavlink.MAV_CMD_DO_SET_MODE, 0, custom,
                                            main, sub, 0, 0, 0, 0)  # fmt: skip

    def _ours(self, custom_mode: int | None) -> bool:
        """Whether ``custom_mode`` is one this process flies (Offboard, GUIDED_NOGPS, GUIDED)."""
        if custom_mode is None:
            return False
        if self.vehicle.autopilot is Autopilot.ARDUPILOT:
            return custom_mode in _OURS_ARDU
        return (custom_mode >> 16) & 0xFF == _PX4_OFFBOARD
