"""The autopilot parameters the pipeline reads, asked for until answered.

* the hover thrust (PX4 MPC_THR_HOVER, ArduCopter MOT_THST_HOVER; normalized 0..1): the
  pipeline's benign setpoint and the thrust its recovery adds to (``Pipeline.hover_thrust``);
* ArduCopter GUID_OPTIONS: only with bit 3 set does GUIDED_NOGPS read SET_ATTITUDE_TARGET's
  thrust as thrust (not as a climb rate), so until then, and when it is off, the process does
  not command an ArduCopter at all (monitor only, said once).

PARAM_REQUEST_READ by name, repeated every ``PARAM_RETRY_US`` while unanswered.
"""

from __future__ import annotations

from crp_onboard.vehicle_state import Autopilot, Notice, VehicleState

HOVER_PARAM = {Autopilot.PX4: "MPC_THR_HOVER", Autopilot.ARDUPILOT: "MOT_THST_HOVER"}
GUID_OPTIONS_THRUST = 8  # ArduCopter GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust
PARAM_RETRY_US = 1_000_000  # re-ask an unanswered parameter after 1 s
HOVER_RANGE = (0.05, 0.95)  # a hover thrust outside it is not believed


class ParameterReader:
    """What is known of the parameters above, and the requests still to make."""

    def __init__(self, mav, vehicle: VehicleState):
        self.mav = mav
        self.vehicle = vehicle
        self.hover_thrust: float | None = None
        self.guided_thrust: bool | None = None  # ArduCopter GUID_OPTIONS bit 3, once read
        self._asked_usec: int | None = None

    def unanswered(self) -> list[str]:
        """The names still to be read from this autopilot."""
        names = []
        if self.vehicle.autopilot in HOVER_PARAM and self.hover_thrust is None:
            names.append(HOVER_PARAM[self.vehicle.autopilot])
        if self.vehicle.autopilot is Autopilot.ARDUPILOT and self.guided_thrust is None:
            names.append("GUID_OPTIONS")
        return names

    def requests(self) -> list:
        """PARAM_REQUEST_READ for every parameter not yet answered."""
        sysid, comp = self.vehicle.target
        return [self.mav.param_request_read_encode(sysid, comp, n.encode(), -1)
                for n in self.unanswered()]  # fmt: skip

    def retry(self, t_usec: int) -> list:
        """The requests again, once a second (from the first sample on) while any is unanswered."""
        if self._asked_usec is None:
            self._asked_usec = t_usec
        elif t_usec - self._asked_usec >= PARAM_RETRY_US:
            self._asked_usec = t_usec
            return self.requests()
        return []

    def value(self, msg) -> list[Notice]:
        """A PARAM_VALUE → what to say about it (GUID_OPTIONS off: monitor only)."""
        pid = msg.param_id
        lo, hi = HOVER_RANGE
        if pid == HOVER_PARAM.get(self.vehicle.autopilot) and lo <= msg.param_value <= hi:
            self.hover_thrust = float(msg.param_value)
        elif pid == "GUID_OPTIONS" and self.vehicle.autopilot is Autopilot.ARDUPILOT:
            known = self.guided_thrust is not None
            self.guided_thrust = bool(int(msg.param_value) & GUID_OPTIONS_THRUST)
            if not self.guided_thrust and not known:
                return [Notice("CRP: GUID_OPTIONS bit 3 off: MONITOR ONLY", 2)]
        return []
