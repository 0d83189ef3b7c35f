"""Where the position-held auto modes fly: missions, Return, and DO_REPOSITION (PX4's navigator).

Everything here is NED metres from the local origin and SI; mission items arrive already
converted (:func:`sitl.server.mission.to_local`). A :class:`Leg` moves a target point (the
"carrot") from a start to an end at a cruise speed, with the acceleration MPC_ACC_HOR at both
ends (v² = 2 a d), and gives the position controller that point and its velocity as the
feed-forward, as PX4's trajectory generator feeds its position controller. A leg whose end lies
beyond a wall keeps pulling the vehicle into it: the position controller does not know the wall
(§4.2.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink


@dataclass
class Leg:
    """A straight path from ``start`` to ``end`` (m NED) at up to ``speed`` horizontally and
    ``vz_up`` / ``vz_down`` vertically (m/s), accelerating and braking at ``accel`` (m/s²)."""

    start: np.ndarray
    end: np.ndarray
    speed: float
    vz_up: float
    vz_down: float
    accel: float
    jerk: float = 4.0  # m/s³: PX4's MPC_JERK_AUTO
    travelled: float = 0.0  # m along the leg
    v: float = 0.0  # m/s along the leg, of the target point
    a: float = 0.0  # m/s² along the leg, of the target point over the last step

    def __post_init__(self):
        self.start = np.array(self.start, dtype=float)  # copies: never a view of the state
        self.end = np.array(self.end, dtype=float)
        d = self.end - self.start
        self.length = float(np.linalg.norm(d))
        self.direction = d / self.length if self.length > 1e-9 else np.zeros(3)
        # the speed along the leg whose horizontal and vertical parts both stay in their limits
        limits = [math.inf]
        horizontal = math.hypot(self.direction[0], self.direction[1])
        if horizontal > 1e-9:
            limits.append(self.speed / horizontal)
        if self.direction[2] < -1e-9:
            limits.append(self.vz_up / -self.direction[2])
        elif self.direction[2] > 1e-9:
            limits.append(self.vz_down / self.direction[2])
        self.v_max = min(limits)

    @property
    def acceleration(self) -> np.ndarray:
        """m/s² NED of the target point: the position controller's feed-forward."""
        return self.direction * self.a

    @property
    def arrived(self) -> bool:
        """The target point is at the end (the vehicle may still be on its way)."""
        return self.travelled >= self.length - 1e-9

    def step(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance the target point by ``dt`` s: (target m NED, velocity feed-forward m/s)."""
        remaining = self.length - self.travelled
        # the braking speed leaves the distance the acceleration needs to build up at the jerk
        # limit (a²/(2 J) of speed, a v/J of distance)
        ramp = self.accel / self.jerk
        v_brake = math.sqrt(2.0 * self.accel * max(remaining - self.v * ramp, 0.0))
        goal = min(self.v_max, v_brake)
        # the acceleration that reaches the goal speed with zero acceleration, moved at most by
        # the jerk limit: PX4's jerk-limited (S-curve) trajectory, in one dimension
        wanted = min(self.accel, max(-self.accel, (goal - self.v) / ramp))
        step = self.jerk * dt
        self.a = min(self.a + step, max(self.a - step, wanted))
        before = self.v
        self.v = min(self.v_max, max(0.0, self.v + self.a * dt))
        if remaining <= self.v * dt or (goal == 0.0 and self.v < 0.05):
            self.v = 0.0
            self.travelled = self.length
        else:
            self.travelled = min(self.length, self.travelled + self.v * dt)
        self.a = (self.v - before) / dt
        if self.arrived:
            self.v, self.a = 0.0, 0.0
        return self.start + self.direction * self.travelled, self.direction * self.v


@dataclass
class NavItem:
    """One mission item as the navigator flies it (MAV_CMD number, NED position or None)."""

    seq: int
    command: int
    position: np.ndarray | None = None  # m NED (None: where the vehicle is)
    hold: float = 0.0  # s to wait at a waypoint (param 1)
    radius: float = math.nan  # m acceptance radius (param 2; NaN: NAV_ACC_RAD)
    params: tuple[float, ...] = field(default_factory=tuple)  # params 1–4 as sent


# the MAV_CMDs the navigator flies or applies
NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = mavlink.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME
NAV_RTL = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND = mavlink.MAV_CMD_NAV_LAND
NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
DO_LAND_START = mavlink.MAV_CMD_DO_LAND_START
NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND,
                          NAV_TAKEOFF})  # fmt: skip
DO_COMMANDS = frozenset({DO_CHANGE_SPEED, DO_LAND_START})


class Navigator:
    """The auto modes' guidance: a leg to fly, or a descent, and the mission's progress.

    ``params`` is the commander's live parameter table (MPC_XY_CRUISE, MPC_ACC_HOR,
    MPC_Z_V_AUTO_UP/DN, MPC_TKO_SPEED, MPC_LAND_SPEED, NAV_ACC_RAD, RTL_RETURN_ALT,
    MIS_TAKEOFF_ALT); ``say`` queues a STATUSTEXT.
    """

    def __init__(self, params: dict, say):
        self.params = params
        self.say = say
        self.cruise: float | None = None  # m/s set by DO_CHANGE_SPEED (None: MPC_XY_CRUISE)
        self.leg: Leg | None = None
        self.descent: np.ndarray | None = None  # (N, E, moving target Down) while landing
        self.items: list[NavItem] = []
        self.index = 0  # the mission item being flown
        self.phase = "idle"  # mission: "leg", "wait", "land", "done"; RTL: "climb", "return"
        self.wait_until = math.inf
        self.reached: list[int] = []  # MISSION_ITEM_REACHED to send
        self.finished = False
        self.rtl_requested = False  # a mission's NAV_RETURN_TO_LAUNCH item
        self._pending: list[NavItem] = []  # an implicit take-off before the first item

    # ----- building blocks -----------------------------------------------------------------
    def speed(self) -> float:
        return self.cruise if self.cruise is not None else self.params["MPC_XY_CRUISE"]

    def fly(self, start, end, speed: float | None = None, vz_up: float | None = None) -> None:
        p = self.params
        # every leg within PX4's velocity limits (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN)
        self.leg = Leg(np.asarray(start, dtype=float), np.asarray(end, dtype=float),
                       min(speed or self.speed(), p["MPC_XY_VEL_MAX"]),
                       min(vz_up or p["MPC_Z_V_AUTO_UP"], p["MPC_Z_VEL_MAX_UP"]),
                       min(p["MPC_Z_V_AUTO_DN"], p["MPC_Z_VEL_MAX_DN"]), p["MPC_ACC_HOR"],
                       jerk=p["MPC_JERK_AUTO"])  # fmt: skip
        self.descent = None

    def land_at(self, pos) -> None:
        """Descend at MPC_LAND_SPEED from ``pos`` (m NED) until the ground stops the vehicle."""
        self.leg = None
        self.descent = np.array(pos, dtype=float)

    def clear(self) -> None:
        self.leg, self.descent, self.phase = None, None, "idle"

    def _radius(self, item: NavItem | None = None) -> float:
        if item is not None and math.isfinite(item.radius):
            return item.radius
        return self.params["NAV_ACC_RAD"]

    def _at_leg_end(self, pos, radius: float) -> bool:
        return (
            self.leg is not None
            and self.leg.arrived
            and (float(np.linalg.norm(pos - self.leg.end)) <= radius)
        )

    # ----- missions ----------------------------------------------------------------------
    def start_mission(self, items: list[NavItem], index: int, pos, landed: bool, home) -> None:
        self.items, self.index, self.finished = items, index, False
        self.reached.clear()
        # a mission's speed is its own: MPC_XY_CRUISE, then the last DO_CHANGE_SPEED before the
        # item it starts from (as PX4 replays the cached items when it resumes)
        self.cruise = None
        for it in items[:index]:
            if it.command == DO_CHANGE_SPEED:
                self.change_speed(it.params[0], it.params[1])
        self.rtl_requested = False
        self._pending = []
        first_nav = next((it for it in items[index:] if it.command in NAV_COMMANDS), None)
        if landed and (first_nav is None or first_nav.command != NAV_TAKEOFF):
            # As PX4: a mission started on the ground takes off to MIS_TAKEOFF_ALT first.
            up = np.array([pos[0], pos[1], home[2] - self.params["MIS_TAKEOFF_ALT"]])
            self._pending = [NavItem(-1, NAV_TAKEOFF, up)]
        self._begin(pos)

    def _current(self) -> NavItem | None:
        if self._pending:
            return self._pending[0]
        return self.items[self.index] if self.index < len(self.items) else None

    def _begin(self, pos) -> None:
        """Start the current item (DO_ items apply at once and move on)."""
        while True:
            item = self._current()
            if item is None:
                self.phase, self.finished = "done", True  # the last leg's end is held
                self.say(6, "Mission finished, loitering")
                return
            if item.command == DO_CHANGE_SPEED:
                self.change_speed(item.params[0], item.params[1])
                self._advance()
                continue
            if item.command == DO_LAND_START:
                self._advance()
                continue
            break
        target = np.array(pos, dtype=float) if item.position is None else item.position.copy()
        target = np.where(np.isnan(target), pos, target)
        if item.command == NAV_RTL:
            self.rtl_requested = True
            self.phase = "rtl"
            return
        if item.command == NAV_TAKEOFF:
            target[0:2] = (
                pos[0:2] if item.position is None or np.isnan(item.position[0]) else target[0:2]
            )
            self.fly(pos, target, vz_up=self.params["MPC_TKO_SPEED"])
        elif item.command == NAV_LAND:
            self.fly(pos, np.array([target[0], target[1], pos[2]]))
        else:
            self.fly(pos, target)
        self.phase = "leg"

    def _advance(self) -> None:
        if self._pending:
            self._pending.pop(0)
        else:
            self.index += 1

    def _mission_step(self, pos, t: float) -> None:
        item = self._current()
        if item is None or self.phase in ("done", "rtl"):
            return
        if self.phase == "leg" and self._at_leg_end(pos, self._radius(item)):
            if item.command == NAV_LAND:
                self.land_at(self.leg.end)
                self.phase = "land"
                return
            if item.seq >= 0:
                self.reached.append(item.seq)
            if item.command == NAV_LOITER_UNLIM:
                self.phase, self.wait_until = "wait", math.inf
                return
            self.phase, self.wait_until = "wait", t + item.hold
        if self.phase == "wait" and t >= self.wait_until - 1e-9:
            hold_at = self.leg.end.copy() if self.leg is not None else np.asarray(pos)
            self._advance()
            self._begin(hold_at)

    def change_speed(self, kind: float, speed: float) -> bool:
        """DO_CHANGE_SPEED (param 1 speed type, param 2 m/s; −1 the default, −2 unchanged)."""
        if not math.isfinite(speed) or speed == -2:
            return True
        if not math.isfinite(kind) or int(kind) not in (
            0,
            1,
        ):  # climb and descent speeds stay MPC_Z_V_AUTO_UP/DN
            return False
        self.cruise = None if speed < 0 else max(0.1, float(speed))
        if self.leg is not None:  # the leg under way continues at the new speed
            old = self.leg
            self.fly(old.start + old.direction * old.travelled, old.end)
            self.leg.v = min(old.v, self.leg.v_max)
        return True

    # ----- return ------------------------------------------------------------------------
    def start_rtl(self, pos, home) -> None:
        """Climb to RTL_RETURN_ALT above home (or stay higher), fly above home, land there."""
        z = min(pos[2], home[2] - self.params["RTL_RETURN_ALT"])
        self.fly(pos, np.array([pos[0], pos[1], z]))
        self.phase = "climb"
        self._home = np.asarray(home, dtype=float).copy()

    def _rtl_step(self, pos) -> None:
        radius = self.params["NAV_ACC_RAD"]
        if self.phase == "climb" and self.leg.arrived and abs(pos[2] - self.leg.end[2]) < radius:
            self.fly(pos, np.array([self._home[0], self._home[1], self.leg.end[2]]))
            self.phase = "return"
        elif self.phase == "return" and self._at_leg_end(pos, radius):
            self.land_at(self.leg.end)
            self.phase = "land"

    # ----- one control period ------------------------------------------------------------
    def step(self, mode_name: str, pos, t: float, dt: float):
        """(target m NED, velocity feed-forward m/s) for this period, or None (hold)."""
        if mode_name == "MISSION":
            self._mission_step(pos, t)
        elif mode_name == "RTL":
            self._rtl_step(pos)
        if self.descent is not None:
            self.descent[2] += self.params["MPC_LAND_SPEED"] * dt
            return self.descent.copy(), np.array([0.0, 0.0, self.params["MPC_LAND_SPEED"]])
        if self.leg is not None:
            return self.leg.step(dt)
        return None
