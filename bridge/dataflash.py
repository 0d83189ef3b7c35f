"""ArduPilot DataFlash logs (``.bin``) as the MAVLink messages ArduCopter would have sent.

Decoded with pymavlink's own DataFlash reader (``pymavlink.DFReader``); the mapping onto
messages is documented once in :mod:`bridge.flightlog`. Before it, the log's framing is walked
here (each message ``0xA3 0x95 type`` then a payload whose length the ``FMT`` messages give),
because DFReader skips bad bytes with a note on stderr and drops a cut-off end silently; only
the messages before the first damage are used, then :class:`~bridge.flightlog.LogError` says
where and what. (Many real logs end inside their last message, e.g. when power is cut at a
crash: such a log is read to its last whole message and then reported as cut off.)

ArduCopter event ids used (``EV.Id``, AP_Logger's LogEvent): ARMED 10, DISARMED 11 (also
``ARM.ArmState``), LAND_COMPLETE 18, NOT_LANDED 28; and ``ERR`` subsystem 12 (crash check) code 1
(crash), after which ArduCopter disarms.
"""

from __future__ import annotations

import contextlib
import io
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from bridge.flightlog import (
    LogError,
    attitude_messages,
    emit,
    imu_messages,
    newest_at_or_before,
    position_messages,
    quaternions_from_euler,
    state_messages,
    statustext,
)

HEAD = (0xA3, 0x95)
FMT_TYPE, FMT_LENGTH = 0x80, 89
EV_ARMED, EV_DISARMED, EV_LAND_COMPLETE, EV_NOT_LANDED = 10, 11, 18, 28
ERR_CRASH_CHECK, ERR_CRASH = 12, 1  # the crash check disarms the motors
MODE_LAND = 9  # ArduCopter's LAND mode number
TYPES = ["IMU", "ATT", "MODE", "EV", "ARM", "ERR", "MSG", "XKF1", "NKF1", "EKF1"]
EKF_POSITION = {3: "XKF1", 2: "NKF1"}  # ATT.AEKF (the active EKF) → its position message
SEVERITY_INFO = 6


def find_damage(data: bytes) -> tuple[int, str] | None:
    """(byte offset, what) of the first damage in a DataFlash log's framing, or None."""
    lengths = {FMT_TYPE: FMT_LENGTH}
    n = len(data)
    pos = 0
    while pos < n:
        if n - pos < 3:
            return (pos, f"message header cut off ({n - pos} of 3 bytes)")
        if data[pos] != HEAD[0] or data[pos + 1] != HEAD[1]:
            return (pos, f"not a DataFlash message (0x{data[pos]:02x} 0x{data[pos + 1]:02x}, "
                         "expected 0xa3 0x95); corrupt")  # fmt: skip
        kind = data[pos + 2]
        length = lengths.get(kind)
        if length is None:
            return (pos, f"message type {kind} that no FMT defines; corrupt")
        if pos + length > n:
            return (pos, f"message cut off ({n - pos} of {length} bytes)")
        if kind == FMT_TYPE:
            lengths[data[pos + 3]] = data[pos + 4]
        pos += length
    return None


def read_dataflash(path: str | Path, dialect) -> Iterator[tuple[int, object]]:
    """(time µs since boot, message) of a DataFlash log in time order; LogError after damage."""
    path = Path(path)
    data = path.read_bytes()
    damage = find_damage(data)
    limit = damage[0] if damage else len(data)
    records = _records(path, limit)
    yield from emit(dialect, _entries(records, dialect))
    if damage:
        raise LogError(f"{path}: byte {damage[0]}: {damage[1]}")


def _records(path: Path, limit: int) -> list[tuple[int, str, dict]]:
    """(time µs, type, fields) of the mapped types that end at or before ``limit``, in time
    order; a message without a time field is placed by :func:`_place_untimed`.

    DFReader parses the FMT messages and indexes every message's offset by type; the few types
    used here are then unpacked from those offsets with the formats' own struct layouts and
    multipliers (DFReader's per-message objects cost ~60 µs each, this ~3 µs).
    """
    # DFReader notes bad bytes on stderr; find_damage has already said where they are
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        try:
            reader = _index(path)
        except Exception as exc:  # whatever a damaged FMT section makes DFReader raise
            raise LogError(f"{path}: not a readable DataFlash log ({exc})") from None
    data = reader.data_map
    found: list[tuple[int, str, dict]] = []  # (offset, type, fields)
    for name in TYPES:
        type_id = reader.name_to_id.get(name)
        if type_id is None:
            continue
        fmt = reader.formats[type_id]
        unpack = struct.Struct(fmt.msg_struct).unpack_from
        columns = fmt.columns
        mults = fmt.msg_mults
        for ofs in reader.offsets[type_id]:
            if ofs + fmt.len > limit:
                break  # offsets are in file order: the rest is past the damage
            values = unpack(data, ofs + 3)
            fields = {}
            for c, v, m in zip(columns, values, mults, strict=False):
                if isinstance(v, bytes):
                    v = v.split(b"\0", 1)[0].decode("utf-8", "replace")
                elif m is not None:
                    v = v * m
                fields[c] = v
            found.append((ofs, name, fields))
    reader.close()
    found.sort(key=lambda r: r[0])  # file order
    out: list[tuple[int, str, dict]] = []
    untimed: list[tuple[str, dict]] = []
    for _ofs, name, f in found:
        t = f.get("TimeUS")
        if t is None and "TimeMS" in f:
            t = f["TimeMS"] * 1000
        if t is None:
            untimed.append((name, f))
            continue
        out += _place_untimed(untimed, out[-1][0] if out else None, int(t))
        untimed.clear()
        out.append((int(t), name, f))
    if untimed and out:
        out += _place_untimed(untimed, out[-1][0], None)
    out.sort(key=lambda r: r[0])  # stable: file order within one time
    return out


def _place_untimed(run: list, before: int | None, after: int | None) -> list:
    """Times for a run of untimed messages between two timed ones: the earlier one's, except
    from an ARMED event on, which take the later one's (logging resumes at arming, after the
    pause DataFlash makes while disarmed)."""
    out, t = [], before if before is not None else after
    for kind, f in run:
        if after is not None and _is_arming(kind, f):
            t = after
        out.append((t, kind, f))
    return out


def _is_arming(kind: str, f: dict) -> bool:
    return (kind == "EV" and int(f["Id"]) == EV_ARMED) or (kind == "ARM" and bool(f["ArmState"]))


def _index(path: Path):
    """DFReader's index of a log (formats, offsets by type) without its clock: its clock
    detection parses every message, and the times are taken from the fields here."""
    from pymavlink import DFReader

    class Index(DFReader.DFReader_binary):
        def init_clock(self):
            self.clock = None

    return Index(str(path), zero_time_base=False)


def _entries(records: list, dialect) -> list:
    imu = [(t, m) for t, k, m in records if k == "IMU" and int(m.get("I", 0)) == 0]
    imu_t = np.array([t for t, _ in imu], dtype=np.int64)
    accel = np.array([(m["AccX"], m["AccY"], m["AccZ"]) for _, m in imu], dtype=float).reshape(
        -1, 3
    )
    gyro = np.array([(m["GyrX"], m["GyrY"], m["GyrZ"]) for _, m in imu], dtype=float).reshape(-1, 3)
    entries = imu_messages(dialect, imu_t, accel, gyro)
    att = [(t, m) for t, k, m in records if k == "ATT"]
    att_t = np.array([t for t, _ in att], dtype=np.int64)
    euler = np.radians(np.array([(m["Roll"], m["Pitch"], m["Yaw"]) for _, m in att], dtype=float))
    euler = euler.reshape(-1, 3)
    euler[:, 2] = (euler[:, 2] + np.pi) % (2 * np.pi) - np.pi  # ATT's yaw is 0…360°
    rates = newest_at_or_before(att_t, imu_t, gyro)
    entries += attitude_messages(dialect, att_t, quaternions_from_euler(euler), euler, rates)
    ekf = _position_source(records)
    pos = [(t, m) for t, k, m in records if k == ekf and int(m.get("C", 0)) == 0]
    if pos:
        pos_t = np.array([t for t, _ in pos], dtype=np.int64)
        xyz = np.array([(m["PN"], m["PE"], m["PD"]) for _, m in pos], dtype=float)
        vel = np.array([(m["VN"], m["VE"], m["VD"]) for _, m in pos], dtype=float)
        entries += position_messages(dialect, pos_t, xyz, vel)
    for t, k, m in records:
        if k == "MSG":
            entries.append((t, 2, statustext(dialect, SEVERITY_INFO, str(m["Message"]))))
    t_end = int(records[-1][0]) if records else 0
    entries += state_messages(dialect, _states(records, dialect), t_end,
                              dialect.MAV_AUTOPILOT_ARDUPILOTMEGA)  # fmt: skip
    return entries


def _position_source(records: list) -> str | None:
    """The EKF message whose position ArduPilot would send: the one ATT.AEKF names, else the
    first logged of XKF1, NKF1, EKF1."""
    logged = {k for _, k, _ in records}
    aekf = next((m.get("AEKF") for _, k, m in records if k == "ATT"), None)
    if aekf in EKF_POSITION and EKF_POSITION[aekf] in logged:
        return EKF_POSITION[aekf]
    return next((k for k in ("XKF1", "NKF1", "EKF1") if k in logged), None)


def _states(records: list, dialect) -> list[tuple[int, dict]]:
    """The vehicle state timeline from ARM, EV, ERR and MODE (see :mod:`bridge.flightlog`)."""
    on_ground, in_air = dialect.MAV_LANDED_STATE_ON_GROUND, dialect.MAV_LANDED_STATE_IN_AIR
    events: list[tuple[int, str, object]] = []  # (t, what, value)
    for t, k, m in records:
        if k == "ARM":
            events.append((t, "armed", bool(m["ArmState"])))
        elif k == "EV":
            ev = int(m["Id"])
            if ev in (EV_ARMED, EV_DISARMED):
                events.append((t, "armed", ev == EV_ARMED))
            elif ev == EV_LAND_COMPLETE:
                events.append((t, "landed", True))
            elif ev == EV_NOT_LANDED:
                events.append((t, "landed", False))
        elif k == "ERR" and int(m["Subsys"]) == ERR_CRASH_CHECK and int(m["ECode"]) == ERR_CRASH:
            events.append((t, "armed", False))
        elif k == "MODE":
            num = m.get("ModeNum")
            events.append((t, "mode", int(num if num is not None else m["Mode"])))
    if not records:
        return []
    first_arm = next((v for _, w, v in events if w == "armed"), None)
    first_land = next((v for _, w, v in events if w == "landed"), None)
    armed = (not first_arm) if first_arm is not None else False
    landed = (not first_land) if first_land is not None else None
    mode = next((v for _, w, v in events if w == "mode"), 0)
    changes = []

    def state(t):
        if landed is None:
            ls = dialect.MAV_LANDED_STATE_UNDEFINED
        elif landed:
            ls = on_ground
        else:
            ls = dialect.MAV_LANDED_STATE_LANDING if mode == MODE_LAND else in_air
        changes.append((t, {"armed": armed, "custom_mode": mode, "landed": ls,
                            "mav_type": dialect.MAV_TYPE_QUADROTOR}))  # fmt: skip

    state(records[0][0])
    for t, what, value in events:
        if what == "armed":
            armed = value
            if not armed:
                landed = True  # a disarmed copter is on the ground (ArduCopter sets it so)
        elif what == "landed":
            landed = value
        else:
            mode = value
        state(t)
    return changes
