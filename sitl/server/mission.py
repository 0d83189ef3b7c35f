"""The MAVLink mission protocol (upload, download, clear, set current) as PX4 serves it.

Upload: the ground station sends MISSION_COUNT; the vehicle asks for each item in turn with
MISSION_REQUEST_INT, re-asking after ``RETRY`` s of wall time (up to ``RETRIES`` times), and
ends with MISSION_ACK (ACCEPTED, or why not). One upload at a time: another client's
MISSION_COUNT meanwhile is refused (DENIED) and its items ignored. Download:
MISSION_REQUEST_LIST is answered with MISSION_COUNT, each MISSION_REQUEST_INT (or the older
MISSION_REQUEST) with MISSION_ITEM_INT, and the client's MISSION_ACK closes it.
MISSION_CLEAR_ALL empties the plan. Only the mission plan (mission_type 0) is stored: a
geofence or rally upload is refused (MAV_MISSION_UNSUPPORTED), their downloads and clears are
of an empty list, as for a PX4 without either.

Items are checked on arrival: the commands the navigator flies (waypoint, take-off, land, loiter,
return) and applies (DO_CHANGE_SPEED, DO_LAND_START), in the global frames with relative or
AMSL altitude, MISSION (for DO_ items) or LOCAL_NED; anything else is refused with a STATUSTEXT
naming the item, and the previous plan stays.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.server import telemetry
from sitl.server.navigator import (
    DO_COMMANDS,
    NAV_COMMANDS,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_RTL,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    NavItem,
)

RETRY = 0.25  # s of wall time before an unanswered MISSION_REQUEST_INT is repeated
RETRIES = 8
MAX_ITEMS = 500

# MAV_MISSION_RESULT
ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
ERROR = mavlink.MAV_MISSION_ERROR
UNSUPPORTED_FRAME = mavlink.MAV_MISSION_UNSUPPORTED_FRAME
UNSUPPORTED = mavlink.MAV_MISSION_UNSUPPORTED
NO_SPACE = mavlink.MAV_MISSION_NO_SPACE
INVALID = mavlink.MAV_MISSION_INVALID
INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE
DENIED = mavlink.MAV_MISSION_DENIED
# MAV_FRAME
GLOBAL = mavlink.MAV_FRAME_GLOBAL
LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
MISSION = mavlink.MAV_FRAME_MISSION
GLOBAL_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
GLOBAL_INT = mavlink.MAV_FRAME_GLOBAL_INT
GLOBAL_RELATIVE_ALT_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
POSITION_FRAMES = frozenset({GLOBAL, LOCAL_NED, GLOBAL_RELATIVE_ALT, GLOBAL_INT,
                             GLOBAL_RELATIVE_ALT_INT})  # fmt: skip


@dataclass(frozen=True)
class Item:
    """A stored MISSION_ITEM_INT, field for field."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @staticmethod
    def from_msg(m) -> Item:
        return Item(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2,
                    m.param3, m.param4, int(m.x), int(m.y), float(m.z))  # fmt: skip

    def problem(self) -> str | None:
        """Why the navigator cannot fly this item, or None."""
        if self.command not in NAV_COMMANDS | DO_COMMANDS:
            return f"command {self.command} not supported"
        if self.command in NAV_COMMANDS and self.frame not in POSITION_FRAMES:
            return f"frame {self.frame} not supported"
        if not math.isfinite(self.z) and self.command in NAV_COMMANDS:
            return "altitude not finite"
        return None

    def to_local(self, home_ned: np.ndarray) -> NavItem:
        """The navigator's item: position in m NED (None where the item means "here")."""
        p = (self.param1, self.param2, self.param3, self.param4)
        here = self.x == 0 and self.y == 0 and self.command in (NAV_LAND, NAV_TAKEOFF)  # in place
        pos = None
        if self.command in NAV_COMMANDS and self.command != NAV_RTL:
            if self.frame == LOCAL_NED:
                pos = np.array([self.x * 1e-4, self.y * 1e-4, self.z])
            elif not here:
                n, e = telemetry.geodetic_to_ne(self.x * 1e-7, self.y * 1e-7)
                pos = np.array([n, e, 0.0])
            if self.frame in (GLOBAL, GLOBAL_INT):  # AMSL
                down = telemetry.HOME_ALT - self.z
            else:  # relative to home
                down = home_ned[2] - self.z
            if pos is None:
                pos = np.array([math.nan, math.nan, down])
            elif self.frame != LOCAL_NED:
                pos[2] = down
        radius = self.param2 if self.command == NAV_WAYPOINT and self.param2 > 0 else math.nan
        holds = self.command in (NAV_WAYPOINT, NAV_LOITER_TIME) and math.isfinite(self.param1)
        hold = self.param1 if holds else 0.0
        return NavItem(self.seq, self.command, pos, max(hold, 0.0), radius, p)


class MissionProtocol:
    """The vehicle's end of the mission protocol; no I/O (``send`` packs and writes)."""

    def __init__(self, mav, send: Callable, say: Callable[[int, str], None]):
        self.mav = mav
        self.send = send
        self.say = say
        self.items: list[Item] = []
        self.current = 0
        self.version = 0  # grows with every accepted plan (the commander restarts on a new one)
        self._upload: list[Item | None] | None = None  # items of an upload under way
        self._peer = (0, 0)
        self._asked_at = 0.0
        self._asked_seq = -1
        self._asks = 0  # requests of ``_asked_seq`` so far
        self.clock = time.monotonic  # s: wall time (a deterministic run may pass another)

    # ----- handlers ----------------------------------------------------------------------
    def handle(self, msg) -> bool:
        """Handle a mission message; False if it is not one."""
        kind = msg.get_type()
        handler = {
            "MISSION_COUNT": self._count,
            "MISSION_ITEM_INT": self._item,
            "MISSION_ITEM": self._item,
            "MISSION_REQUEST_LIST": self._request_list,
            "MISSION_REQUEST_INT": self._request,
            "MISSION_REQUEST": self._request,
            "MISSION_CLEAR_ALL": self._clear,
            "MISSION_SET_CURRENT": self._set_current,
            "MISSION_ACK": lambda m: None,  # the end of a download: nothing to do
        }.get(kind)
        if handler is None:
            return False
        handler(msg)
        return True

    def _ack(self, msg, result: int, mission_type: int = 0) -> None:
        self.send(self.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                              result, mission_type))  # fmt: skip

    def _count(self, msg) -> None:
        kind = getattr(msg, "mission_type", 0)
        if kind != 0:
            self.say(4, f"Mission upload refused: type {kind} (geofence/rally) not supported")
            self._ack(msg, UNSUPPORTED, kind)
            return
        if msg.count > MAX_ITEMS:
            self.say(4, f"Mission upload refused: {msg.count} items, at most {MAX_ITEMS}")
            self._ack(msg, NO_SPACE)
            return
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._upload is not None and sender != self._peer:
            # one transfer at a time, as PX4's mission manager: another client's waits
            self.say(4, "Mission upload refused: another upload is in progress")
            self._ack(msg, DENIED)
            return
        self._peer = sender
        if msg.count == 0:
            self._accept([])
            self._ack(msg, ACCEPTED)
            return
        self._upload = [None] * msg.count
        self._ask(0)

    def _ask(self, seq: int) -> None:
        self._asks = self._asks + 1 if seq == self._asked_seq else 1
        self._asked_seq, self._asked_at = seq, self.clock()
        self.send(self.mav.mission_request_int_encode(*self._peer, seq, 0))

    def _next_missing(self) -> int | None:
        for i, it in enumerate(self._upload or []):
            if it is None:
                return i
        return None

    def _item(self, msg) -> None:
        if getattr(msg, "mission_type", 0) != 0:
            return
        if self._upload is None:  # PX4 answers a stray item with an error
            self._ack(msg, ERROR)
            return
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self._peer:
            return  # an item from another client than the one uploading: not part of it
        expected = self._next_missing()
        if msg.seq != expected:
            self._ask(expected)  # out of order: ask again for the one we need
            return
        item = Item.from_msg(msg)
        if msg.get_type() == "MISSION_ITEM":  # the float form: degrees, not degE7
            item = Item(item.seq, item.frame, item.command, item.current, item.autocontinue,
                        item.param1, item.param2, item.param3, item.param4,
                        round(msg.x * 1e7), round(msg.y * 1e7), item.z)  # fmt: skip
        problem = item.problem()
        if problem is not None:
            self._upload = None
            self.say(4, f"Mission rejected: item {msg.seq}: {problem}")
            self._ack(msg, UNSUPPORTED_FRAME if "frame" in problem else UNSUPPORTED)
            return
        self._upload[msg.seq] = item
        following = self._next_missing()
        if following is None:
            self._accept(self._upload)
            self._upload = None
            self._ack(msg, ACCEPTED)
        else:
            self._ask(following)

    def _accept(self, items: list[Item]) -> None:
        self.items = list(items)
        self.current = 0
        self.version += 1
        if items:
            self.say(6, f"Mission accepted: {len(items)} items")

    def _request_list(self, msg) -> None:
        kind = getattr(msg, "mission_type", 0)
        count = len(self.items) if kind == 0 else 0
        self.send(self.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                count, kind))  # fmt: skip

    def _request(self, msg) -> None:
        if getattr(msg, "mission_type", 0) != 0 or not 0 <= msg.seq < len(self.items):
            self._ack(msg, INVALID_SEQUENCE, getattr(msg, "mission_type", 0))
            return
        it = self.items[msg.seq]
        self.send(self.mav.mission_item_int_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame, it.command,
            int(it.seq == self.current), it.autocontinue, it.param1, it.param2, it.param3,
            it.param4, it.x, it.y, it.z, 0))  # fmt: skip

    def _clear(self, msg) -> None:
        if getattr(msg, "mission_type", 0) == 0:
            self._accept([])
        self._ack(msg, ACCEPTED, getattr(msg, "mission_type", 0))

    def _set_current(self, msg) -> None:
        if 0 <= msg.seq < len(self.items):
            self.current = msg.seq
            self.version += 1
        else:
            self.say(4, f"Mission item {msg.seq} does not exist: {len(self.items)} items")

    # ----- time ------------------------------------------------------------------------
    def tick(self) -> None:
        """Repeat an unanswered item request; give the upload up after RETRIES."""
        if self._upload is None or self.clock() - self._asked_at < RETRY:
            return
        if self._asks >= RETRIES:
            self._upload = None
            self.say(4, "Mission upload timed out: the plan is unchanged")
            return
        self._ask(self._next_missing())
