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
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from bridge.flightlog import (
    LogError,
    attitude_messages,
    emit,
    first_disorder,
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
            problem = _fmt_problem(data[pos + 3 : pos + FMT_LENGTH])
            if problem:
                return (pos, f"a FMT message that does not parse ({problem}); corrupt")
            lengths[data[pos + 3]] = data[pos + 4]
        pos += length
    return None


def _fmt_problem(body: bytes) -> str | None:
    """What is wrong with a FMT message's body (Type, Length, Name, Format, Columns), or None:
    its name must be printable and its format DataFlash's (pymavlink's table).

    Its declared length is what frames the log, as ArduPilot's own tools read it (pymavlink's
    DFReader); it need not be what the format packs: ArduCopter 3.4 declares BAR3 as 33 bytes
    whose format packs 29, and its messages are 33 bytes long. A type whose length is shorter
    than its format cannot be decoded (:func:`_records` skips it) but still frames."""
    from pymavlink.DFReader import FORMAT_TO_STRUCT

    name = body[2:6].split(b"\0", 1)[0]
    fmt = body[6:22].split(b"\0", 1)[0].decode("latin-1")
    if not name or not all(48 <= c < 123 for c in name):
        return f"name {name!r}"
    unknown = [c for c in fmt if c not in FORMAT_TO_STRUCT]
    if unknown:
        return f"{name.decode()}: format character {unknown[0]!r}"
    if body[1] < 3:
        return f"{name.decode()}: length {body[1]}, shorter than a message header"
    return None


def read_dataflash(path: str | Path, dialect) -> Iterator[tuple[int, object]]:
    """(time µs since boot, message) of a DataFlash log in time order; LogError after damage."""
    path = Path(path)
    data = path.read_bytes()
    damage = find_damage(data)
    if damage is None:
        records, disorder = _records(path, path)
    else:
        # DFReader is handed only what precedes the damage: its indexer would note every bad
        # byte after it on the process's stderr (from C), and index past it
        with tempfile.TemporaryDirectory() as tmp:
            prefix = Path(tmp) / "prefix.bin"
            prefix.write_bytes(data[: damage[0]])
            try:
                records, disorder = _records(path, prefix)
            except LogError:  # what precedes is no log by itself (e.g. its FMTs are cut)
                raise LogError(f"{path}: byte {damage[0]}: {damage[1]}") from None
    yield from emit(dialect, _entries(records, dialect))
    if disorder is not None:
        damage = disorder
    if damage:
        raise LogError(f"{path}: byte {damage[0]}: {damage[1]}")


def _records(path: Path, source: Path) -> tuple[list[tuple[int, str, dict]], tuple | None]:
    """(time µs, type, fields) of the mapped types in ``source`` (the log, or what precedes its
    damage) in time order, and the first time stamp out of its type's order as (byte offset,
    what) or None: only the messages before it are kept. A message without a time field is
    placed by :func:`_place_untimed`.

    DFReader parses the FMT messages and indexes every message's offset by type; the few types
    used here are then unpacked from those offsets with the formats' own struct layouts and
    multipliers (DFReader's per-message objects cost ~60 µs each, this ~3 µs).
    """
    # DFReader notes bad bytes on stderr; find_damage has already said where they are
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        try:
            reader = _index(source)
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
        if struct.calcsize(fmt.msg_struct) + 3 > fmt.len:
            continue  # its messages are shorter than its format: nothing to decode them by
        columns = fmt.columns
        mults = fmt.msg_mults
        for ofs in reader.offsets[type_id]:
            if ofs + fmt.len > reader.data_len:
                break  # a cut-off last message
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
    disorder = _disorder(found)
    if disorder is not None:
        found = [r for r in found if r[0] < disorder[2]]
    out: list[tuple[int, str, dict]] = []
    untimed: list[tuple[str, dict]] = []
    for _ofs, name, f in found:
        t = _time(f)
        if t is None:
            untimed.append((name, f))
            continue
        out += _place_untimed(untimed, out[-1][0] if out else None, t)
        untimed.clear()
        out.append((t, name, f))
    if untimed and out:
        out += _place_untimed(untimed, out[-1][0], None)
    out.sort(key=lambda r: r[0])  # stable: file order within one time
    return out, (disorder[:2] if disorder else None)


def _time(f: dict) -> int | None:
    if "TimeUS" in f:
        return int(f["TimeUS"])
    if "TimeMS" in f:
        return int(f["TimeMS"]) * 1000
    return None


def _disorder(found: list) -> tuple[int, str, int] | None:
    """(byte offset, what, the first offset not to keep) at the first pair of one type's time
    stamps that cannot both be right (:data:`bridge.flightlog.MAX_TIME_STEP_US`)."""
    by_type: dict[str, list[tuple[int, int]]] = {}
    for ofs, name, f in found:
        t = _time(f)
        if t is not None:
            by_type.setdefault(name, []).append((ofs, t))
    first = None
    for name, rows in by_type.items():
        i = first_disorder(np.array([t for _, t in rows], dtype=np.int64))
        if i is None:
            continue
        (ofs_a, t_a), (ofs_b, t_b) = rows[i], rows[i + 1]
        if first is None or ofs_a < first[2]:
            first = (ofs_b, f"{name} time stamp {t_b} µs after {t_a} µs (byte {ofs_a}); corrupt",
                     ofs_a)  # fmt: skip
    return first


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
