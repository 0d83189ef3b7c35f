"""Vehicle-state awareness: which autopilot the pipeline serves, and whether it may act.

Fed with the decoded fields of the autopilot's HEARTBEAT, EXTENDED_SYS_STATE and SYS_STATUS
(no I/O, no clock: every call carries the IMU time stamp ``now_usec`` of the newest sample,
so a replayed log gives the same decisions as the live flight), it knows:

* the autopilot: the (system, component) given (``--target-system/--target-component``), by
  default the vehicle's own system and MAV_COMP_ID_AUTOPILOT1, whichever component speaks
  first; its HEARTBEAT must say an autopilot (``autopilot`` not MAV_AUTOPILOT_INVALID, which a
  ground station's and a companion's own HEARTBEAT say) and a vehicle's ``type`` (not a
  camera's, a gimbal's, …: :data:`NOT_AN_AUTOPILOT`). Its kind (PX4, ArduPilot, or an
  autopilot crp does not know how to command: monitor only) comes from that HEARTBEAT. Any
  other component claiming to be an autopilot (a spoofed 1:2 arriving first) is said and
  ignored;
* armed (MAV_MODE_FLAG_SAFETY_ARMED in ``base_mode``), the flight mode (``custom_mode``, named
  in PX4's or ArduCopter's numbering), the landed state (MAV_LANDED_STATE_*), and the health of
  the accelerometer and gyro (SYS_STATUS).

:meth:`VehicleState.gate` says whether collision detection may be armed: only while the vehicle
is armed and in the air (``[vehicle]`` in params/pipeline.toml), never while the autopilot
reports it is landing, landed or on the ground, never on stale vehicle state, and only in the
flight modes it takes over (:func:`takeover_modes`: by default PX4 POSCTL, ALTCTL, HOLD,
MISSION, RTL, OFFBOARD and ArduCopter ALT_HOLD, LOITER, POSHOLD, GUIDED, AUTO, RTL; the manual
modes, where the pilot flies the attitude, only with ``manual_takeover``). A take-off
that the process watched (not armed or not in the air, then both) arms detection only
``arm_delay`` s later, so that lift-off (ground contact, ground effect) is not taken for a
wall; a process started in flight arms at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

from crp_onboard.params import VehicleParams

# ArduCopter's flight-mode numbers (HEARTBEAT.custom_mode, MAV_CMD_DO_SET_MODE param 2), as
# ArduPilot's Copter documentation lists them; the names are the ones ArduPilot, MAVProxy and
# Mission Planner show. (Tested against pymavlink's ardupilotmega COPTER_MODE enum.)
ARDUCOPTER_MODES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE",
    16: "POSHOLD", 17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS",
    21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID",
    26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE",
}  # fmt: skip
ARDUCOPTER_NUMBERS = {name: number for number, name in ARDUCOPTER_MODES.items()}
# The modes a recovery hands back to when the one flown before it is not one to go back to:
# the ones the process itself flies (GUIDED_NOGPS), and those that are not flying (LAND) or
# that would fly back into the wall on their own (AUTO, GUIDED: their target may be beyond it;
# RTL, SMART_RTL, AUTO_RTL: a path chosen before the collision).
ARDUCOPTER_NO_RETURN = frozenset({"GUIDED_NOGPS", "LAND", "AUTO", "GUIDED", "RTL", "SMART_RTL",
                                  "AUTO_RTL", "THROW", "TURTLE", "FLIP", "AUTOTUNE"})  # fmt: skip

# PX4's (main, sub) mode numbers in custom_mode (px4_custom_mode.h): main << 16 | sub << 24
PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
                  7: "STABILIZED", 8: "RATTITUDE"}  # fmt: skip
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                      8: "FOLLOW_TARGET", 9: "PRECLAND"}  # fmt: skip

# Names a user may give for PX4 modes in ``px4_takeover_modes``, as QGroundControl calls them
PX4_ALIASES = {"HOLD": "AUTO_LOITER", "MISSION": "AUTO_MISSION", "RTL": "AUTO_RTL",
               "RETURN": "AUTO_RTL", "LAND": "AUTO_LAND", "TAKEOFF": "AUTO_TAKEOFF",
               "POSITION": "POSCTL", "ALTITUDE": "ALTCTL"}  # fmt: skip
PX4_MODE_NAMES = frozenset(
    [n for n in PX4_MAIN_MODES.values() if n != "AUTO"]
    + [f"AUTO_{n}" for n in PX4_AUTO_SUB_MODES.values()]
)
# where the pilot flies the attitude: taken over only with manual_takeover
PX4_MANUAL = frozenset({"MANUAL", "STABILIZED", "ACRO"})
ARDUCOPTER_MANUAL = frozenset({"STABILIZE", "ACRO"})
# the modes this process itself flies a recovery in (always its own)
OWN_MODES = {"PX4": "OFFBOARD", "ArduPilot": "GUIDED_NOGPS"}

LANDED_STATE_NAMES = {
    mavlink.MAV_LANDED_STATE_UNDEFINED: "undefined",
    mavlink.MAV_LANDED_STATE_ON_GROUND: "on the ground",
    mavlink.MAV_LANDED_STATE_IN_AIR: "in the air",
    mavlink.MAV_LANDED_STATE_TAKEOFF: "taking off",
    mavlink.MAV_LANDED_STATE_LANDING: "landing",
}
_IMU_SENSORS = mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
# HEARTBEAT types that are components of a vehicle or of the ground, never its autopilot (some
# cameras and gimbals fill ``autopilot`` with GENERIC, so that field alone does not say)
NOT_AN_AUTOPILOT = frozenset(
    getattr(mavlink, f"MAV_TYPE_{name}")
    for name in ("GCS", "ONBOARD_CONTROLLER", "GIMBAL", "ADSB", "CAMERA", "CHARGING_STATION",
                 "FLARM", "SERVO", "ODID", "BATTERY", "PARACHUTE", "LOG", "OSD", "IMU", "GPS",
                 "WINCH", "ANTENNA_TRACKER")
    if hasattr(mavlink, f"MAV_TYPE_{name}")
)  # fmt: skip


class Autopilot(Enum):
    """How the pipeline takes and hands back control (``MAV_AUTOPILOT`` of the HEARTBEAT)."""

    PX4 = "PX4"  # Offboard, then Hold or Position
    ARDUPILOT = "ArduPilot"  # GUIDED_NOGPS, then the mode flown before (or LOITER / ALT_HOLD)
    UNKNOWN = "unknown"  # monitor only: detection, CRI and status, no commands

    @staticmethod
    def from_heartbeat(autopilot: int) -> Autopilot:
        if autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return Autopilot.PX4
        if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return Autopilot.ARDUPILOT
        return Autopilot.UNKNOWN


def mode_name(autopilot: Autopilot, custom_mode: int | None) -> str:
    """The flight mode's name as the autopilot's own tools show it."""
    if custom_mode is None:
        return "unknown"
    if autopilot is Autopilot.ARDUPILOT:
        return ARDUCOPTER_MODES.get(custom_mode, f"mode {custom_mode}")
    if autopilot is Autopilot.PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = PX4_MAIN_MODES.get(main, f"main {main}")
        return f"AUTO_{PX4_AUTO_SUB_MODES.get(sub, sub)}" if main == 4 else name
    return f"custom mode {custom_mode}"


def _mode_list(text: str, autopilot: str) -> tuple[list[str], list[str]]:
    """(modes, unknown names) of a comma-separated list, PX4's aliases resolved."""
    names = [n.strip().upper() for n in text.split(",") if n.strip()]
    if autopilot == "PX4":
        names = [PX4_ALIASES.get(n, n) for n in names]
        known = PX4_MODE_NAMES
    else:
        known = frozenset(ARDUCOPTER_MODES.values())
    return names, [n for n in names if n not in known]


def takeover_modes(p: VehicleParams, autopilot: Autopilot) -> frozenset[str]:
    """The flight modes (as :func:`mode_name` names them) a collision is taken over in."""
    if autopilot is Autopilot.PX4:
        names, _ = _mode_list(p.px4_takeover_modes, "PX4")
        manual = PX4_MANUAL
    elif autopilot is Autopilot.ARDUPILOT:
        names, _ = _mode_list(p.ardupilot_takeover_modes, "ArduPilot")
        manual = ARDUCOPTER_MANUAL
    else:
        return frozenset()
    out = set(names) | {OWN_MODES[autopilot.value]}
    if p.manual_takeover:
        out |= manual
    return frozenset(out)


def check_takeover_modes(p: VehicleParams, source: str) -> list[str]:
    """Problems with the takeover-mode lists (unknown names, manual modes without
    ``manual_takeover``), one line each, for the parameter loader."""
    problems = []
    for key, kind, manual in (
        ("px4_takeover_modes", "PX4", PX4_MANUAL),
        ("ardupilot_takeover_modes", "ArduPilot", ARDUCOPTER_MANUAL),
    ):
        text = getattr(p, key)
        names, unknown = _mode_list(text, kind)
        allowed = sorted(PX4_MODE_NAMES | PX4_ALIASES.keys() if kind == "PX4"
                         else ARDUCOPTER_MODES.values())  # fmt: skip
        if unknown:
            problems.append(f"{source}: [vehicle].{key} = {text!r}: not {kind} mode(s) "
                            f"{', '.join(unknown)} (allowed: {', '.join(allowed)})")  # fmt: skip
        hands_on = [n for n in names if n in manual]
        if hands_on and not p.manual_takeover:
            problems.append(
                f"{source}: [vehicle].{key} = {text!r}: {', '.join(hands_on)} "
                "is a manual mode: taken over only with manual_takeover = true"
            )
    return problems


def describe_takeover(p: VehicleParams, autopilot: Autopilot) -> str:
    """What the process says at start-up about the modes it takes over."""
    px4 = autopilot is Autopilot.PX4
    given = p.px4_takeover_modes if px4 else p.ardupilot_takeover_modes
    shown = [n.strip().upper() for n in given.split(",") if n.strip()]  # the user's names
    manual = PX4_MANUAL if px4 else ARDUCOPTER_MANUAL
    text = f"CRP: takes over in {', '.join(shown) or 'no mode'}"
    if p.manual_takeover:
        return text + f" (manual modes {', '.join(sorted(manual))} too)"
    return text + f"; never in {', '.join(sorted(manual))} (manual_takeover off)"


@dataclass(frozen=True)
class Notice:
    """Something the process must say (console and STATUSTEXT)."""

    text: str
    severity: int = 6  # MAV_SEVERITY: 6 INFO, 5 NOTICE, 4 WARNING, 2 CRITICAL
    key: str = ""  # what repeats are recognised by (empty: the text)


class VehicleState:
    """The autopilot's state as its telemetry reports it (see module docstring)."""

    def __init__(self, params: VehicleParams | None = None, system: int = 1,
                 component: int | None = None):  # fmt: skip
        self.p = params or VehicleParams()
        self.system = system  # the target system (the companion's own system id by default)
        # the target component: MAV_COMP_ID_AUTOPILOT1 unless told (never who spoke first)
        self.component = component if component is not None else mavlink.MAV_COMP_ID_AUTOPILOT1
        self.known = False  # an autopilot HEARTBEAT from the target has arrived
        self.autopilot = Autopilot.UNKNOWN
        self.autopilot_type = mavlink.MAV_AUTOPILOT_INVALID
        self.mav_type = 0
        self.armed: bool | None = None
        self.base_mode = 0
        self.custom_mode: int | None = None
        self.landed_state = mavlink.MAV_LANDED_STATE_UNDEFINED
        self.landed_state_seen = False
        self.imu_healthy = True  # SYS_STATUS: accelerometer and gyro healthy (or not reported)
        self.last_heartbeat_usec: int | None = None
        self._ready_since: int | None = None  # µs: armed and in the air since
        self._was_unready = False  # seen not armed or not in the air: a take-off is watched
        self.foreign_autopilots: set[tuple[int, int]] = set()
        self.modes: frozenset[str] = frozenset()  # taken over in (once the autopilot is known)

    # ----- identity ---------------------------------------------------------------------
    @property
    def target(self) -> tuple[int, int]:
        """(system, component) of the autopilot served; commands go there."""
        return (self.system, self.component)

    def is_autopilot(self, system: int, component: int) -> bool:
        """True for messages from the autopilot this process serves."""
        return (system, component) == self.target

    @property
    def mode(self) -> str:
        return mode_name(self.autopilot, self.custom_mode)

    # ----- input --------------------------------------------------------------------------
    def heartbeat(self, system: int, component: int, mav_type: int, autopilot: int,
                  base_mode: int, custom_mode: int,
                  now_usec: int | None) -> list[Notice]:  # fmt: skip
        """One HEARTBEAT from anyone; returns what must be said about it."""
        if autopilot == mavlink.MAV_AUTOPILOT_INVALID or mav_type in NOT_AN_AUTOPILOT:
            return []  # a ground station, a companion, a camera: not an autopilot
        out: list[Notice] = []
        if (system, component) != self.target:
            if (system, component) not in self.foreign_autopilots:
                self.foreign_autopilots.add((system, component))
                out.append(Notice(f"CRP: autopilot {system}:{component} ignored, serving "
                                  f"{self.system}:{self.component}", 4))  # fmt: skip
            return out
        if not self.known:
            self.known = True
            self.autopilot_type = autopilot
            self.autopilot = Autopilot.from_heartbeat(autopilot)
            self.mav_type = mav_type
            if self.autopilot is Autopilot.UNKNOWN:
                out.append(Notice(f"CRP: autopilot type {autopilot} unknown: MONITOR ONLY, "
                                  "no commands", 2))  # fmt: skip
            else:
                out.append(Notice(f"CRP: serving {self.autopilot.value} {system}:{component}"))
                self.modes = takeover_modes(self.p, self.autopilot)
                out.append(Notice(describe_takeover(self.p, self.autopilot), 5))
        self.base_mode, self.custom_mode = base_mode, custom_mode
        self.armed = bool(base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if now_usec is not None:
            self.last_heartbeat_usec = now_usec
        return out

    def extended_sys_state(self, landed_state: int) -> None:
        """EXTENDED_SYS_STATE from the autopilot (the caller has checked the sender)."""
        self.landed_state = landed_state
        self.landed_state_seen = True

    def sys_status(self, present: int, enabled: int, health: int) -> None:
        """SYS_STATUS from the autopilot: an accelerometer or gyro that is present and enabled
        but not healthy makes every sample suspect."""
        watched = present & enabled & _IMU_SENSORS
        self.imu_healthy = (health & watched) == watched

    # ----- the decision ---------------------------------------------------------------------
    def gate(self, now_usec: int) -> str | None:
        """None if collision detection may be armed at ``now_usec``, else why not."""
        p = self.p
        if not self.known:
            return "no autopilot HEARTBEAT yet"
        if self.last_heartbeat_usec is not None and now_usec - self.last_heartbeat_usec > (
            p.state_timeout * 1e6
        ):
            return f"no HEARTBEAT for {(now_usec - self.last_heartbeat_usec) / 1e6:.1f} s"
        if not self.imu_healthy:
            return "the autopilot reports its accelerometer or gyro unhealthy"
        if p.require_armed and not self.armed:
            reason = "disarmed"
        elif p.require_in_air and self.landed_state != mavlink.MAV_LANDED_STATE_IN_AIR:
            reason = LANDED_STATE_NAMES.get(self.landed_state, "landed state unknown")
            if not self.landed_state_seen:
                reason = "no landed state (EXTENDED_SYS_STATE)"
        else:
            reason = None
        if reason is not None:
            self._ready_since = None
            self._was_unready = True
            return reason
        if self._ready_since is None:
            self._ready_since = now_usec
        if self._was_unready and now_usec - self._ready_since < p.arm_delay * 1e6:
            return f"in the air for less than {p.arm_delay:g} s"
        if self.modes and self.mode not in self.modes:
            return f"flight mode {self.mode} not taken over"
        return None

    def handback_custom_mode(self, prior: int | None) -> int:
        """The ArduCopter mode a recovery hands back to, ``prior`` being the one flown before."""
        p = self.p
        if p.ardupilot_handback == "prior" and prior is not None:
            name = ARDUCOPTER_MODES.get(prior)
            if name is not None and name not in ARDUCOPTER_NO_RETURN:
                return prior
        choice = p.ardupilot_handback if p.ardupilot_handback != "prior" else p.ardupilot_fallback
        return ARDUCOPTER_NUMBERS[choice.upper()]
