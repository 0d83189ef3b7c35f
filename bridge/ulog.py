"""PX4 ULog (``.ulg``) as the MAVLink messages PX4 would have sent (see :mod:`bridge.flightlog`).

Parsed with pyulog (PX4's own ULog reader; ``pip install "crp[logs]"``), which is optional so
that the onboard install stays small: only this module needs it. Before pyulog sees the file, its
message framing is walked once here (16-byte header, then ``uint16 size, uint8 type, payload``
messages), so that damage is found with its byte offset: pyulog reads past a cut-off end silently
and resynchronizes over corrupt bytes. Only the bytes before the damage are handed to pyulog;
their messages are yielded, then :class:`~bridge.flightlog.LogError` says where and what.
"""

from __future__ import annotations

import contextlib
import io
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from bridge.flightlog import (
    ULOG_MAGIC,
    LogError,
    attitude_messages,
    emit,
    euler_from_quaternions,
    first_disorder,
    imu_messages,
    newest_at_or_before,
    position_messages,
    state_messages,
    statustext,
)

TOPICS = ["sensor_combined", "vehicle_attitude", "vehicle_local_position", "vehicle_status",
          "vehicle_land_detected"]  # fmt: skip
# ULog message types (PX4's file format): flag bits, format, info, info multiple, parameter,
# parameter default, add/remove subscription, data, logging, tagged logging, sync, dropout
MESSAGE_TYPES = frozenset(b"BFIMPQARDLCSO")
ACCEL_TIME_INVALID = 0x7FFFFFFF  # sensor_combined.accelerometer_timestamp_relative: no accel

# vehicle_status.nav_state → PX4's MAVLink custom mode (main mode, sub mode), as PX4's commander
# maps them (px4_custom_mode.h); states PX4 has since renumbered (6–9, 16) are left out.
PX4_MAIN = {"manual": 1, "altctl": 2, "posctl": 3, "auto": 4, "acro": 5, "offboard": 6,
            "stabilized": 7, "termination": 10}  # fmt: skip
PX4_AUTO = {"takeoff": 2, "loiter": 3, "mission": 4, "rtl": 5, "land": 6, "follow_target": 8,
            "precland": 9, "vtol_takeoff": 10}  # fmt: skip
NAV_STATE_MODE = {
    0: ("manual", 0),
    1: ("altctl", 0),
    2: ("posctl", 0),
    3: ("auto", "mission"),
    4: ("auto", "loiter"),
    5: ("auto", "rtl"),
    10: ("acro", 0),
    12: ("auto", "land"),  # DESCEND: PX4 reports it as AUTO.LAND
    13: ("termination", 0),
    14: ("offboard", 0),
    15: ("stabilized", 0),
    17: ("auto", "takeoff"),
    18: ("auto", "land"),
    19: ("auto", "follow_target"),
    20: ("auto", "precland"),
    21: ("posctl", 1),  # ORBIT
    22: ("auto", "vtol_takeoff"),
}
NAV_LANDING = {12, 18, 20}  # descend, auto land, precision land
NAV_TAKEOFF = {17, 22}
ARMING_STATE_ARMED = 2


def px4_custom_mode(nav_state: int) -> int:
    """HEARTBEAT.custom_mode of a PX4 nav_state: main mode << 16 | sub mode << 24 (0: unknown)."""
    main, sub = NAV_STATE_MODE.get(int(nav_state), (None, 0))
    if main is None:
        return 0
    sub_id = PX4_AUTO[sub] if isinstance(sub, str) else sub
    return (PX4_MAIN[main] << 16) | (sub_id << 24)


MAX_MESSAGE_SIZE = 10_000  # bytes: larger is a corrupt size field (pyulog's own limit)
RESYNC_MESSAGES = 16  # whole messages in a row that must frame from a candidate offset


def find_damage(data: bytes) -> tuple[int, str] | None:
    """(byte offset, what) of the first damage in a ULog's framing, or None if it is whole."""
    skipped, end = scan(data)
    if skipped:
        return skipped[0][0], skipped[0][2]
    return end


def scan(data: bytes) -> tuple[list[tuple[int, int, str]], tuple[int, str] | None]:
    """Walk a ULog's framing: ([(start, end, what)] of corrupt spans skipped, (offset, what) of
    a cut-off end or None).

    Corrupt bytes inside the file (ULog has no checksums: a bit flipped in a size or type field)
    are skipped to the first offset from which :data:`RESYNC_MESSAGES` whole messages follow in a
    row (or the file ends cleanly), as pyulog itself resynchronizes byte by byte; a data message
    of a subscription never added (a corrupt msg_id) is skipped with it. A file cut off inside its
    last message (power cut at a crash) ends at that message."""
    n = len(data)
    if n < 16:
        return [], (n, f"header cut off ({n} of 16 bytes)")
    unpack = struct.Struct("<HB").unpack_from
    subscribed: set[int] = set()
    skipped: list[tuple[int, int, str]] = []

    def problem(pos: int) -> str | None:
        """What is wrong with the message at ``pos`` (None: it frames; "end": cut off)."""
        if pos + 3 > n:
            return "end"
        size, kind = unpack(data, pos)
        if kind not in MESSAGE_TYPES or size == 0 or size > MAX_MESSAGE_SIZE:
            return f"not a ULog message (type 0x{kind:02x}, size {size}); corrupt"
        if pos + 3 + size > n:
            return "end"
        if kind == ord("D") and size >= 2:
            msg_id = data[pos + 3] | data[pos + 4] << 8
            if msg_id not in subscribed:
                return f"a data message of msg_id {msg_id}, never subscribed; corrupt"
        return None

    def frames_from(pos: int) -> bool:
        ids = set(subscribed)
        for _ in range(RESYNC_MESSAGES):
            if pos + 3 > n:
                return pos == n
            size, kind = unpack(data, pos)
            if kind not in MESSAGE_TYPES or size == 0 or size > MAX_MESSAGE_SIZE:
                return False
            if pos + 3 + size > n:
                return False
            if kind == ord("A") and size >= 3:
                ids.add(data[pos + 4] | data[pos + 5] << 8)
            elif kind == ord("D") and (size < 2 or (data[pos + 3] | data[pos + 4] << 8) not in ids):
                return False
            pos += 3 + size
        return True

    pos = 16
    while pos < n:
        what = problem(pos)
        if what == "end":
            if pos + 3 > n:
                return skipped, (pos, f"message header cut off ({n - pos} of 3 bytes)")
            size = unpack(data, pos)[0]
            return skipped, (pos, f"message cut off ({n - pos - 3} of {size} bytes)")
        if what is not None:
            if what.startswith("a data message"):  # it frames: only its msg_id is corrupt
                resume = pos + 3 + unpack(data, pos)[0]
            else:
                resume = next((p for p in range(pos + 1, n) if frames_from(p)), n)
            skipped.append((pos, resume, what))
            pos = resume
            continue
        size, kind = unpack(data, pos)
        if kind == ord("A") and size >= 3:
            subscribed.add(data[pos + 4] | data[pos + 5] << 8)
        pos += 3 + size
    return skipped, None


def _load(path: Path, data: bytes):
    try:
        from pyulog import ULog
    except ImportError:
        raise LogError(f'{path}: reading PX4 ULog needs pyulog: pip install "crp[logs]"') from None
    # pyulog prints what it finds odd; the damage is reported here instead, once
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            return ULog(io.BytesIO(data), TOPICS, disable_str_exceptions=True)
        except Exception as exc:  # pyulog's own ULogException and whatever a bad file raises
            raise LogError(f"{path}: not a readable ULog ({exc})") from None


def _topic(ulog, name: str):
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return d.data
    return None


def _cols(d: dict, names: list[str]) -> np.ndarray:
    return np.column_stack([np.asarray(d[k], dtype=float) for k in names])


def read_ulog(path: str | Path, dialect, notes: list[str] | None = None
              ) -> Iterator[tuple[int, object]]:  # fmt: skip
    """(time µs since boot, message) of a ULog in time order; LogError after a cut-off end or
    a corrupt time stamp. Corrupt spans inside the file are skipped (:func:`scan`), each said
    in ``notes`` (byte offsets, what)."""
    path = Path(path)
    data = path.read_bytes()
    if not data.startswith(ULOG_MAGIC):
        raise LogError(f"{path}: byte 0: not a ULog (no ULog header)")
    skipped, damage = scan(data)
    whole = data[: damage[0]] if damage else data
    if skipped:  # pyulog is handed the messages only, without the corrupt bytes
        parts, last = [], 0
        for start, end, what in skipped:
            parts.append(whole[last:start])
            last = end
            if notes is not None:
                notes.append(f"byte {start}: {what}: skipped {end - start} bytes, the framing "
                             f"resumes at byte {end}")  # fmt: skip
        parts.append(whole[last:])
        whole = b"".join(parts)
    try:
        ulog = _load(path, whole)
    except LogError:
        if damage:  # what precedes the damage is not a log by itself: the damage is the news
            raise LogError(f"{path}: byte {damage[0]}: {damage[1]}") from None
        raise
    entries = _entries(ulog, dialect)
    disorder = _disorder(ulog)
    if disorder is not None:  # keep what comes before the corrupt time stamp
        entries = [e for e in entries if e[0] <= disorder[0]]
    t_end = max((e[0] for e in entries), default=0)
    states = [c for c in _states(ulog, dialect) if c[0] <= t_end]
    entries += state_messages(dialect, states, t_end, dialect.MAV_AUTOPILOT_PX4)
    yield from emit(dialect, entries)
    if disorder is not None:
        raise LogError(f"{path}: {disorder[1]}")
    if damage:
        raise LogError(f"{path}: byte {damage[0]}: {damage[1]}")


def _disorder(ulog) -> tuple[int, str] | None:
    """(the last time to keep, what) at the first time stamp out of order in a topic used."""
    first = None
    topics = [(n, _topic(ulog, n)) for n in TOPICS]
    topics.append(("logged messages", {"timestamp": [m.timestamp for m in ulog.logged_messages]}))
    for name, d in topics:
        if d is None:
            continue
        t = np.asarray(d["timestamp"], dtype=np.int64)
        i = first_disorder(t)
        if i is None:
            continue
        keep = int(t[i - 1]) if i > 0 else -1
        what = (f"{name} sample {i + 1}: time stamp {int(t[i + 1])} µs after {int(t[i])} µs; "
                "corrupt")  # fmt: skip
        if first is None or keep < first[0]:
            first = (keep, what)
    return first


def _entries(ulog, dialect) -> list:
    entries: list = []
    imu_t = np.zeros(0, dtype=np.int64)
    gyro = np.zeros((0, 3))
    sc = _topic(ulog, "sensor_combined")
    if sc is not None:
        keep = np.asarray(sc["accelerometer_timestamp_relative"]) != ACCEL_TIME_INVALID
        imu_t = np.asarray(sc["timestamp"], dtype=np.int64)[keep]
        accel = _cols(sc, [f"accelerometer_m_s2[{i}]" for i in range(3)])[keep]
        gyro = _cols(sc, [f"gyro_rad[{i}]" for i in range(3)])[keep]
        entries += imu_messages(dialect, imu_t, accel, gyro)
    va = _topic(ulog, "vehicle_attitude")
    if va is not None:
        att_t = np.asarray(va["timestamp"], dtype=np.int64)
        q = _cols(va, [f"q[{i}]" for i in range(4)])
        if "rollspeed" in va:  # PX4 ≤ 1.10 logged the estimator's rates with the attitude
            rates = _cols(va, ["rollspeed", "pitchspeed", "yawspeed"])
        else:
            rates = newest_at_or_before(att_t, imu_t, gyro)
        entries += attitude_messages(dialect, att_t, q, euler_from_quaternions(q), rates)
    lp = _topic(ulog, "vehicle_local_position")
    if lp is not None:
        pos_t = np.asarray(lp["timestamp"], dtype=np.int64)
        entries += position_messages(dialect, pos_t, _cols(lp, ["x", "y", "z"]),
                                     _cols(lp, ["vx", "vy", "vz"]))  # fmt: skip
    for m in ulog.logged_messages:
        # ULog log levels are syslog's ('0'..'7' as characters), numbered as MAV_SEVERITY
        level = int(m.log_level) - (ord("0") if int(m.log_level) >= ord("0") else 0)
        entries.append((int(m.timestamp), 2, statustext(dialect, min(max(level, 0), 7),
                                                        m.message)))  # fmt: skip
    return entries


def _states(ulog, dialect) -> list[tuple[int, dict]]:
    """The vehicle state timeline from vehicle_status and vehicle_land_detected."""
    events: list[tuple[int, str, object]] = []
    vs = _topic(ulog, "vehicle_status")
    if vs is None:
        return []  # no arming state nor mode: no HEARTBEAT rather than a made-up one
    types = vs.get("system_type", np.full(len(vs["timestamp"]), 0))
    for t, arming, nav, mav_type in zip(vs["timestamp"], vs["arming_state"], vs["nav_state"],
                                        types, strict=True):  # fmt: skip
        events.append((int(t), "status", (int(arming), int(nav), int(mav_type))))
    ld = _topic(ulog, "vehicle_land_detected")
    if ld is not None:
        for t, landed in zip(ld["timestamp"], ld["landed"], strict=True):
            events.append((int(t), "landed", bool(landed)))
    events.sort(key=lambda e: e[0])
    state = {"armed": False, "custom_mode": 0, "mav_type": dialect.MAV_TYPE_QUADROTOR,
             "landed": dialect.MAV_LANDED_STATE_UNDEFINED}  # fmt: skip
    nav, landed = None, None
    changes: list[tuple[int, dict]] = []
    for t, kind, value in events:
        if kind == "status":
            arming, nav, mav_type = value
            state["armed"] = arming == ARMING_STATE_ARMED
            state["custom_mode"] = px4_custom_mode(nav)
            state["mav_type"] = mav_type or dialect.MAV_TYPE_QUADROTOR
        else:
            landed = value
        if landed is None:
            state["landed"] = dialect.MAV_LANDED_STATE_UNDEFINED
        elif landed:
            state["landed"] = dialect.MAV_LANDED_STATE_ON_GROUND
        elif nav in NAV_LANDING:
            state["landed"] = dialect.MAV_LANDED_STATE_LANDING
        elif nav in NAV_TAKEOFF:
            state["landed"] = dialect.MAV_LANDED_STATE_TAKEOFF
        else:
            state["landed"] = dialect.MAV_LANDED_STATE_IN_AIR
        if nav is None:
            continue  # no HEARTBEAT before the first vehicle_status: its mode is not known
        changes.append((t, dict(state)))
    return changes
