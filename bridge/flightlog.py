"""Any flight log as the MAVLink messages the autopilot would have sent: one path for all formats.

:func:`open_flight_log` tells a PX4 ULog (``.ulg``), an ArduPilot DataFlash log (``.bin``) and
a MAVLink telemetry log (``.tlog``) apart by their first bytes (not by the file name) and yields
``(time µs, message)`` in time order, each message a pymavlink message of crp's dialect with the
autopilot's source ids, so that ``crp replay`` and ``crp gap`` read the three the same way.

A tlog holds the messages themselves (:func:`bridge.tlog.read_tlog`, time = the recorder's Unix
time stamp). A ULog or a DataFlash log holds the autopilot's internal topics instead; they are
mapped onto the messages PX4 and ArduPilot send over MAVLink, with the autopilot's own time
stamps (µs since its boot), once, here:

=====================  ==================================  ==================================
message                PX4 ULog (:mod:`bridge.ulog`)        ArduPilot .bin (:mod:`bridge.dataflash`)
=====================  ==================================  ==================================
HIGHRES_IMU            ``sensor_combined`` (instance 0):    ``IMU`` instance 0 (``I`` = 0, or the
                       ``accelerometer_m_s2`` specific      ``IMU`` of logs with ``IMU2``):
                       force m/s² FRD, ``gyro_rad`` rad/s   ``AccX..Z`` m/s² FRD, ``GyrX..Z``
                       FRD; ``time_usec`` = ``timestamp``   rad/s FRD; ``time_usec`` = ``TimeUS``
                       (the gyro sample's, µs since boot)   (or ``TimeMS`` × 1000)
ATTITUDE_QUATERNION    ``vehicle_attitude`` ``q`` (w, x,    ``ATT`` ``Roll``, ``Pitch``, ``Yaw``
                       y, z: FRD → NED, Hamilton);          (degrees, Z-Y-X) → rad → q;
                       ``time_boot_ms`` = ``timestamp``     ``time_boot_ms`` = its time // 1000
                       // 1000
ATTITUDE               Euler angles Z-Y-X of that q (rad)   ``ATT`` in rad (yaw wrapped to ±π)
rates of both          ``rollspeed..`` of the topic where   the newest ``IMU`` instance 0 gyro
                       logged (PX4 ≤ 1.10), else the        at or before the attitude (rad/s)
                       newest ``sensor_combined`` gyro at
                       or before the attitude (rad/s)
HEARTBEAT              ``vehicle_status``: MAV_AUTOPILOT_   MAV_AUTOPILOT_ARDUPILOTMEGA,
                       PX4, ``system_type`` (MAV_TYPE;      MAV_TYPE_QUADROTOR; armed from
                       QUADROTOR if absent); armed =        ``ARM.ArmState`` or ``EV`` 10/11
                       ``arming_state`` == 2; custom mode   (ARMED/DISARMED), disarmed by the
                       = PX4's (main << 16 | sub << 24)     crash check (``ERR`` 12/1); custom
                       from ``nav_state``                   mode = ArduCopter's mode number
                                                            (``MODE.ModeNum`` or ``Mode``)
EXTENDED_SYS_STATE     ``vehicle_land_detected.landed`` →   ``EV`` LAND_COMPLETE (18) → ON_GROUND,
                       ON_GROUND, else LANDING in the       NOT_LANDED (28) → IN_AIR, DISARMED
                       land/descend/precland modes,         (or crash check) → ON_GROUND; IN_AIR
                       TAKEOFF in auto take-off, IN_AIR     in LAND mode (9) → LANDING; before
                                                            the first event: the opposite of
                                                            its state
LOCAL_POSITION_NED     ``vehicle_local_position`` ``x..z``  the EKF's ``PN, PE, PD, VN, VE, VD``
                       (m, NED), ``vx..vz`` (m/s);          (m, m/s, NED), core 0 of the EKF
                       ``time_boot_ms`` = ``timestamp``     that ``ATT.AEKF`` names (``XKF1``
                       // 1000                              EKF3, ``NKF1`` EKF2), else the first
                                                            of ``XKF1``, ``NKF1``, ``EKF1``
STATUSTEXT             logged messages (``L``: PX4's        ``MSG`` (the texts ArduPilot sends
                       mavlink log), severity = log level   as STATUSTEXT), severity INFO
=====================  ==================================  ==================================

Every message has source system 1, component 1 (MAV_COMP_ID_AUTOPILOT1), as an autopilot sends
them. HEARTBEAT and EXTENDED_SYS_STATE are sent when the state changes and at 1 Hz in between, as
an autopilot streams them. A DataFlash message without a time field (``MODE``, ``EV``, ``ERR`` of
ArduCopter ≤ 3.4) takes the time of the timed message before it, except from an ARMED event on,
which take the next one's: DataFlash stops writing while disarmed, so a crash check's ERR belongs
before the pause and the ARMED event where logging resumes. Before its first arm/disarm event a
log's armed state is the opposite of that event's; with no event at all it is reported disarmed.
Messages of equal time keep this order: HEARTBEAT, EXTENDED_SYS_STATE, STATUSTEXT, HIGHRES_IMU,
attitude, LOCAL_POSITION_NED. Units SI, frames FRD body / NED, as the messages define them.

A log that is damaged (cut off, bytes that are not a message where one must start, or a time
stamp out of its topic's order) yields everything before the damage and then raises
:class:`LogError` naming the file, the byte offset (or the topic and sample) and what was wrong;
a file that is none of the three formats raises it at once. A ULog's corrupt bytes inside the
file are the exception: they are skipped to where whole messages frame again, as pyulog does
(ULog files from the field carry such bit rot), and said in :attr:`FlightLog.notes`. Neither
ULog nor DataFlash has checksums: corrupt bytes inside a message's payload are found only where
they break its framing or its time stamp.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

AUTOPILOT_IDS = (1, 1)  # (system, component) an autopilot sends from: MAV_COMP_ID_AUTOPILOT1
STATE_PERIOD_US = 1_000_000  # HEARTBEAT and EXTENDED_SYS_STATE at 1 Hz between changes
ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_HEAD = b"\xa3\x95\x80"  # HEAD1, HEAD2, then the first message: a FMT (type 128)
FORMATS = {"ulog": "PX4 ULog", "dataflash": "ArduPilot DataFlash", "tlog": "MAVLink tlog"}

# Order of messages with equal time stamps (see the module docstring).
ORDER = {"HEARTBEAT": 0, "EXTENDED_SYS_STATE": 1, "STATUSTEXT": 2, "HIGHRES_IMU": 3}
HIGHRES_IMU_ACCEL_GYRO = 0b111111  # fields_updated: x/y/z acc and gyro only
# A topic's time stamps only grow; one that goes back, or jumps ahead by more than a day, is a
# corrupt time stamp (neither format has checksums: corrupt payload bytes show only this way).
MAX_TIME_STEP_US = 86_400_000_000


class LogError(ValueError):
    """A flight log that is damaged, of no known format, or cannot be read; says where."""


def detect_format(path: str | Path) -> str:
    """``"ulog"``, ``"dataflash"`` or ``"tlog"`` from the file's first bytes; LogError if none."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such log")
    with path.open("rb") as f:
        head = f.read(16)
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(DATAFLASH_HEAD):
        return "dataflash"
    # a tlog record: an 8-byte big-endian Unix time stamp in µs, then a MAVLink 2 or 1 frame
    # (the stamp is not checked: crp's SITL records its simulated clock, from 0)
    if len(head) >= 9 and head[8] in (0xFD, 0xFE):
        return "tlog"
    shown = head[:8].hex(" ") or "empty"
    raise LogError(f"{path}: byte 0: not a flight log (starts {shown}); expected a PX4 ULog "
                   "(.ulg), an ArduPilot DataFlash log (.bin) or a MAVLink tlog")  # fmt: skip


class FlightLog:
    """The (time µs, message) iterator :func:`open_flight_log` returns, with the damage the
    reader skipped and read past in :attr:`notes` (each "byte N: what"; filled as it reads)."""

    def __init__(self, messages: Iterator[tuple[int, object]], notes: list[str]):
        self._messages = iter(messages)
        self.notes = notes

    def __iter__(self) -> FlightLog:
        return self

    def __next__(self) -> tuple[int, object]:
        return next(self._messages)


def open_flight_log(path: str | Path, dialect=None) -> FlightLog:
    """(time µs, message) of any flight log in time order (see the module docstring)."""
    if dialect is None:
        from bridge.dialect import load

        dialect = load()
    kind = detect_format(path)
    notes: list[str] = []
    if kind == "ulog":
        from bridge.ulog import read_ulog

        return FlightLog(read_ulog(path, dialect, notes), notes)
    if kind == "dataflash":
        from bridge.dataflash import read_dataflash

        return FlightLog(read_dataflash(path, dialect), notes)
    from bridge.tlog import read_tlog

    return FlightLog(read_tlog(path, dialect), notes)


# ----- shared by the ULog and DataFlash readers ---------------------------------------------
def euler_from_quaternions(q: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw (rad, Z-Y-X) of (N, 4) Hamilton quaternions (w, x, y, z)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def quaternions_from_euler(e: np.ndarray) -> np.ndarray:
    """(N, 4) Hamilton quaternions (w, x, y, z), body FRD → NED, of (N, 3) Z-Y-X Euler (rad)."""
    cr, sr = np.cos(e[:, 0] / 2), np.sin(e[:, 0] / 2)
    cp, sp = np.cos(e[:, 1] / 2), np.sin(e[:, 1] / 2)
    cy, sy = np.cos(e[:, 2] / 2), np.sin(e[:, 2] / 2)
    return np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])  # fmt: skip


def first_disorder(t: np.ndarray) -> int | None:
    """Index i of the first pair (t[i], t[i+1]) of a topic's time stamps that cannot both be
    right (see :data:`MAX_TIME_STEP_US`), or None."""
    if len(t) < 2:
        return None
    dt = np.diff(np.asarray(t, dtype=np.int64))
    bad = np.flatnonzero((dt < 0) | (dt > MAX_TIME_STEP_US))
    return int(bad[0]) if len(bad) else None


def newest_at_or_before(t_query: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` row of the newest ``t`` ≤ each ``t_query`` (the first row before any)."""
    if len(t) == 0:
        return np.zeros((len(t_query), values.shape[1] if values.ndim > 1 else 1))
    i = np.clip(np.searchsorted(t, t_query, side="right") - 1, 0, len(t) - 1)
    return values[i]


def imu_messages(dialect, t_us: np.ndarray, accel: np.ndarray, gyro: np.ndarray) -> list:
    """(time, order, message) HIGHRES_IMU entries (specific force m/s², rates rad/s, FRD)."""
    make = dialect.MAVLink_highres_imu_message
    out = []
    for t, a, g in zip(t_us.tolist(), accel.tolist(), gyro.tolist(), strict=True):
        out.append((t, 3, make(t, a[0], a[1], a[2], g[0], g[1], g[2], 0.0, 0.0, 0.0, 0.0, 0.0,
                               0.0, 0.0, HIGHRES_IMU_ACCEL_GYRO, 0)))  # fmt: skip
    return out


def attitude_messages(dialect, t_us: np.ndarray, q: np.ndarray, euler: np.ndarray,
                      rates: np.ndarray) -> list:  # fmt: skip
    """(time, order, message) ATTITUDE_QUATERNION and ATTITUDE entries for each attitude."""
    quat = dialect.MAVLink_attitude_quaternion_message
    att = dialect.MAVLink_attitude_message
    out = []
    for t, qq, e, w in zip(t_us.tolist(), q.tolist(), euler.tolist(), rates.tolist(),
                           strict=True):  # fmt: skip
        ms = (t // 1000) & 0xFFFFFFFF
        out.append((t, 4, quat(ms, qq[0], qq[1], qq[2], qq[3], w[0], w[1], w[2], [0.0] * 4)))
        out.append((t, 5, att(ms, e[0], e[1], e[2], w[0], w[1], w[2])))
    return out


def position_messages(dialect, t_us: np.ndarray, pos: np.ndarray, vel: np.ndarray) -> list:
    """(time, order, message) LOCAL_POSITION_NED entries (m, m/s, NED from the local origin)."""
    make = dialect.MAVLink_local_position_ned_message
    out = []
    for t, p, v in zip(t_us.tolist(), pos.tolist(), vel.tolist(), strict=True):
        out.append((t, 6, make((t // 1000) & 0xFFFFFFFF, p[0], p[1], p[2], v[0], v[1], v[2])))
    return out


def state_messages(dialect, changes: list[tuple[int, dict]], t_end: int, autopilot: int) -> list:
    """HEARTBEAT and EXTENDED_SYS_STATE entries from a state timeline.

    ``changes`` is [(time µs, state)] in time order, each state a dict with ``armed`` (bool),
    ``custom_mode`` (int), ``mav_type`` (int) and ``landed`` (a MAV_LANDED_STATE); a message goes
    out at each change of what it carries and every :data:`STATE_PERIOD_US` until ``t_end``.
    """
    out: list = []
    if not changes:
        return out
    armed_flag = dialect.MAV_MODE_FLAG_SAFETY_ARMED
    custom_flag = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

    def heartbeat(s):
        base = custom_flag | (armed_flag if s["armed"] else 0)
        status = dialect.MAV_STATE_ACTIVE if s["armed"] else dialect.MAV_STATE_STANDBY
        return dialect.MAVLink_heartbeat_message(s["mav_type"], autopilot, base,
                                                 s["custom_mode"], status, 3)  # fmt: skip

    def sys_state(s):
        return dialect.MAVLink_extended_sys_state_message(dialect.MAV_VTOL_STATE_UNDEFINED,
                                                          s["landed"])  # fmt: skip

    for keys, order, make in (
        (("armed", "custom_mode", "mav_type"), 0, heartbeat),
        (("landed",), 1, sys_state),
    ):
        last_key = None
        last_t = -math.inf
        for i, (t, s) in enumerate(changes):
            key = tuple(s[k] for k in keys)
            t_next = changes[i + 1][0] if i + 1 < len(changes) else t_end + 1
            if key != last_key:
                out.append((t, order, make(s)))
                last_key, last_t = key, t
            # the 1 Hz repeats until the next change
            tick = last_t + STATE_PERIOD_US
            while tick < t_next and tick <= t_end:
                out.append((int(tick), order, make(s)))
                last_t = tick
                tick += STATE_PERIOD_US
    return out


def statustext(dialect, severity: int, text: str):
    return dialect.MAVLink_statustext_message(severity, text.encode("utf-8", "replace")[:50], 0,
                                              0)  # fmt: skip


def emit(dialect, entries: Iterable[tuple[int, int, object]]) -> Iterator[tuple[int, object]]:
    """Sort (time, order, message) entries by time then order, pack each as the autopilot
    (system 1, component 1) so that it is what a parsed frame would be, and yield them."""
    mav = dialect.MAVLink(None, srcSystem=AUTOPILOT_IDS[0], srcComponent=AUTOPILOT_IDS[1])
    for t, _order, msg in sorted(entries, key=lambda e: (e[0], e[1])):
        msg.pack(mav)
        yield t, msg
