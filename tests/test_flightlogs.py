"""Real flight logs in: PX4 ULog and ArduPilot DataFlash mapped onto the tlog path's messages.

On the real corpus (``reallogs`` fixture, ../shared/reallogs): frames and units checked by
physics (a vehicle at rest on the ground measures a specific force of −g along body z, FRD), the
attitude messages agree with each other, the vehicle state (armed, landed, mode) changes where
MANIFEST.md says the flight's events are, and damaged copies (made in tmp_path) are read up to
the damage and then stopped with the file, the byte offset and what was wrong.
"""

from __future__ import annotations

import math
import re
import sys

import numpy as np
import pytest

from bridge.dataflash import find_damage as dataflash_damage
from bridge.dialect import load as load_dialect
from bridge.flightlog import LogError, detect_format, open_flight_log
from bridge.ulog import find_damage as ulog_damage

G = 9.80665
PX4_HOVER = "px4_fmuv6c_quadx_stabilized_lowhover_takeoff_land.ulg"
PX4_AIRBORNE = "px4_fmuv3_quad_airborne_start_descent_landing_lowrate.ulg"
AP_NEW = "ardupilot_cuavv5nano_quadx_poshold_straightline_goodprops.bin"  # ArduCopter 4.1.3
AP_OLD = "ardupilot_erlepxf_quad_crash_flip_lowalt.bin"  # ArduCopter 3.3: untimed EV and MODE
AP_REARMED = "ardupilot_erlepxf_quad_crash_then_loiter_rtl_land.bin"


@pytest.fixture(scope="module")
def dialect():
    return load_dialect()


def _read(path, dialect):
    return list(open_flight_log(path, dialect))


def _state_changes(msgs, kind, field):
    """(time µs, value) at each change of a HEARTBEAT/EXTENDED_SYS_STATE field."""
    out, last = [], None
    for t, m in msgs:
        if m.get_type() == kind:
            v = field(m)
            if v != last:
                out.append((t, v))
                last = v
    return out


def _armed(dialect):
    return lambda m: bool(m.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED)


@pytest.fixture(scope="module")
def px4(reallogs, dialect):
    return _read(reallogs / PX4_HOVER, dialect)


@pytest.fixture(scope="module")
def ardupilot(reallogs, dialect):
    return _read(reallogs / AP_NEW, dialect)


def test_the_format_is_told_by_content_not_by_name(reallogs, tmp_path):
    tlog = "mavlink_arducopter_pixhawk1_quad_indoor_althold_hover.tlog"
    for name, kind in ((PX4_HOVER, "ulog"), (AP_NEW, "dataflash"), (tlog, "tlog")):
        renamed = tmp_path / "flight.log"
        renamed.write_bytes((reallogs / name).read_bytes()[:4096])
        assert detect_format(renamed) == kind


@pytest.mark.parametrize("which", ["px4", "ardupilot"])
def test_messages_are_the_autopilots_in_time_order(which, request):
    msgs = request.getfixturevalue(which)
    times = [t for t, _ in msgs]
    assert times == sorted(times)
    assert {(m.get_srcSystem(), m.get_srcComponent()) for _, m in msgs} == {(1, 1)}
    # one IMU (instance 0): its samples strictly one after the other (the .bin logs three)
    imu_t = [m.time_usec for _, m in msgs if m.get_type() == "HIGHRES_IMU"]
    assert np.all(np.diff(imu_t) > 0)
    # each is a packed frame, as a parsed message is
    assert all(m.get_msgbuf()[0] == 0xFD for _, m in msgs[:50])


@pytest.mark.parametrize("which", ["px4", "ardupilot"])
def test_at_rest_before_take_off_the_imu_reads_minus_g_on_body_z(which, request):
    msgs = request.getfixturevalue(which)
    landed = _state_changes(msgs, "EXTENDED_SYS_STATE", lambda m: m.landed_state)
    take_off = next(t for t, v in landed if v == 2)  # MAV_LANDED_STATE_IN_AIR
    acc = np.array([(m.xacc, m.yacc, m.zacc) for t, m in msgs
                    if m.get_type() == "HIGHRES_IMU" and t < take_off - 2e6])  # fmt: skip
    gyro = np.array([(m.xgyro, m.ygyro, m.zgyro) for t, m in msgs
                     if m.get_type() == "HIGHRES_IMU" and t < take_off - 2e6])  # fmt: skip
    assert len(acc) > 50
    mean = acc.mean(axis=0)
    # FRD body, specific force in m/s²: gravity's reaction points up, i.e. along −z
    assert mean[2] == pytest.approx(-G, abs=0.3)
    assert math.hypot(mean[0], mean[1]) < 1.0  # level within ~6°
    assert np.abs(gyro.mean(axis=0)).max() < 0.05  # rad/s, not deg/s


@pytest.mark.parametrize("which", ["px4", "ardupilot"])
def test_attitude_quaternion_and_euler_agree(which, request):
    msgs = request.getfixturevalue(which)
    quat = [m for _, m in msgs if m.get_type() == "ATTITUDE_QUATERNION"]
    euler = [m for _, m in msgs if m.get_type() == "ATTITUDE"]
    assert len(quat) == len(euler) > 100
    for q, e in list(zip(quat, euler, strict=True))[::50]:
        assert q.time_boot_ms == e.time_boot_ms
        w, x, y, z = q.q1, q.q2, q.q3, q.q4
        assert w * w + x * x + y * y + z * z == pytest.approx(1.0, abs=1e-3)
        # the Z-Y-X angles of the quaternion, computed here independently
        roll = math.atan2(2 * (w * x + y * z), w * w - x * x - y * y + z * z)
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - x * z))))
        yaw = math.atan2(2 * (w * z + x * y), w * w + x * x - y * y - z * z)
        assert (roll, pitch) == pytest.approx((e.roll, e.pitch), abs=1e-3)
        assert math.remainder(yaw - e.yaw, 2 * math.pi) == pytest.approx(0, abs=1e-3)
        assert abs(e.pitch) < math.radians(60)  # radians, not degrees


def test_px4_state_follows_the_flight(px4, dialect):
    """MANIFEST: armed on the ground, take-off detected 5.2 s, landing detected 90.8 s (from the
    ULog header time); Stabilized mode throughout."""
    start = 104_889_396  # the ULog header's time stamp (µs), MANIFEST's zero
    beats = [m for _, m in px4 if m.get_type() == "HEARTBEAT"]
    assert {m.autopilot for m in beats} == {dialect.MAV_AUTOPILOT_PX4}
    assert {m.type for m in beats} == {dialect.MAV_TYPE_QUADROTOR}
    assert beats[0].base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    assert beats[0].custom_mode == 7 << 16  # PX4 main mode 7: STABILIZED
    landed = _state_changes(px4, "EXTENDED_SYS_STATE", lambda m: m.landed_state)
    on, air = dialect.MAV_LANDED_STATE_ON_GROUND, dialect.MAV_LANDED_STATE_IN_AIR
    assert [v for _, v in landed] == [on, air, on]
    assert (landed[1][0] - start) / 1e6 == pytest.approx(5.2, abs=0.3)
    assert (landed[2][0] - start) / 1e6 == pytest.approx(90.8, abs=0.3)
    # at 1 Hz between changes, as an autopilot streams them
    gaps = np.diff([t for t, m in px4 if m.get_type() == "HEARTBEAT"])
    assert gaps.max() <= 1_000_000


def test_ardupilot_state_follows_the_flight(ardupilot, dialect):
    """MANIFEST (times from the first IMU sample): armed 9.1 s, take-off 26 s (NOT_LANDED),
    landed 88.1 s (LAND_COMPLETE), disarmed 90.1 s; PosHold (ArduCopter mode 16)."""
    t0 = next(t for t, m in ardupilot if m.get_type() == "HIGHRES_IMU")
    beats = [m for _, m in ardupilot if m.get_type() == "HEARTBEAT"]
    assert {m.autopilot for m in beats} == {dialect.MAV_AUTOPILOT_ARDUPILOTMEGA}
    assert {m.custom_mode for m in beats} == {16}
    armed = _state_changes(ardupilot, "HEARTBEAT", _armed(dialect))
    assert [v for _, v in armed] == [False, True, False]
    assert [round((t - t0) / 1e6, 1) for t, _ in armed[1:]] == pytest.approx([9.1, 90.1], abs=0.1)
    landed = _state_changes(ardupilot, "EXTENDED_SYS_STATE", lambda m: m.landed_state)
    on, air = dialect.MAV_LANDED_STATE_ON_GROUND, dialect.MAV_LANDED_STATE_IN_AIR
    assert [v for _, v in landed] == [on, air, on]
    assert [(t - t0) / 1e6 for t, _ in landed[1:]] == pytest.approx([26.0, 88.1], abs=0.15)


def test_old_ardupilot_untimed_events_and_the_crash_check(reallogs, dialect):
    """ArduCopter 3.3 logs EV and MODE without a time; logging stops while disarmed. The crash
    check (ERR 12/1, MANIFEST 30.9 s) disarms; the re-arm belongs where logging resumes (~53 s),
    not before the gap."""
    msgs = _read(reallogs / AP_REARMED, dialect)
    t0 = next(t for t, m in msgs if m.get_type() == "HIGHRES_IMU")
    armed = _state_changes(msgs, "HEARTBEAT", _armed(dialect))
    # the log starts with the ARMED event (logging starts at arming)
    assert [v for _, v in armed] == [False, True, False, True]
    arm, disarm, rearm = ((t - t0) / 1e6 for t, _ in armed[1:])
    assert arm == pytest.approx(0.0, abs=0.05)
    assert disarm == pytest.approx(30.9, abs=0.2)
    assert rearm > 50.0
    imu_t = np.array([t for t, m in msgs if m.get_type() == "HIGHRES_IMU"])
    resumed = imu_t[np.argmax(np.diff(imu_t)) + 1]
    assert abs(armed[3][0] - resumed) < 100_000  # within 0.1 s of the resumed IMU stream
    # ArduCopter ALT_HOLD (2) at the start, LAND (9) before the crash
    modes = [v for _, v in _state_changes(msgs, "HEARTBEAT", lambda m: m.custom_mode)]
    assert modes[:3] == [2, 5, 9]


def test_a_log_starting_in_the_air_says_so(reallogs, dialect):
    msgs = _read(reallogs / PX4_AIRBORNE, dialect)
    landed = _state_changes(msgs, "EXTENDED_SYS_STATE", lambda m: m.landed_state)
    assert landed[0][1] in (dialect.MAV_LANDED_STATE_IN_AIR, dialect.MAV_LANDED_STATE_LANDING)
    assert landed[-1][1] == dialect.MAV_LANDED_STATE_ON_GROUND


# ----- damage ---------------------------------------------------------------------------------
def _message_start_near(data: bytes, fraction: float, kind: str) -> int:
    """The offset of the first message starting after ``fraction`` of the file."""
    if kind == "ulog":
        pos, n = 16, len(data)
        while pos < n * fraction:
            pos += 3 + int.from_bytes(data[pos : pos + 2], "little")
        return pos
    lengths, pos = {0x80: 89}, 0
    while pos < len(data) * fraction:
        if data[pos + 2] == 0x80:
            lengths[data[pos + 3]] = data[pos + 4]
        pos += lengths[data[pos + 2]]
    return pos


@pytest.mark.parametrize("name,kind", [(PX4_HOVER, "ulog"), (AP_NEW, "dataflash")])
def test_a_truncated_log_yields_what_precedes_then_says_where(name, kind, reallogs, tmp_path,
                                                              dialect):  # fmt: skip
    data = (reallogs / name).read_bytes()
    whole = _read(reallogs / name, dialect)
    cut = _message_start_near(data, 0.6, kind) + 5  # five bytes into a message
    path = tmp_path / f"cut.{kind}"
    path.write_bytes(data[:cut])
    got = []
    with pytest.raises(LogError, match=rf"cut\.{kind}: byte {cut - 5}: message cut off "
                                       r"\(\d+ of \d+ bytes\)"):  # fmt: skip
        for t, m in open_flight_log(path, dialect):
            got.append((t, m))
    imu = [m.time_usec for _, m in got if m.get_type() == "HIGHRES_IMU"]
    imu_whole = [m.time_usec for _, m in whole if m.get_type() == "HIGHRES_IMU"]
    # everything before the damage, as in the whole log, and nothing after it
    assert 0.4 * len(imu_whole) < len(imu) < 0.8 * len(imu_whole)
    assert imu == imu_whole[: len(imu)]


def test_corrupt_bytes_stop_a_dataflash_log_at_their_offset(reallogs, tmp_path, dialect):
    data = bytearray((reallogs / AP_NEW).read_bytes())
    at = _message_start_near(bytes(data), 0.5, "dataflash")
    data[at : at + 3] = b"\x00\x00\x00"
    path = tmp_path / "bad.dataflash"
    path.write_bytes(bytes(data))
    n = 0
    with pytest.raises(LogError, match=rf"bad\.dataflash: byte {at}: not a DataFlash message"):
        for _ in open_flight_log(path, dialect):
            n += 1
    assert n > 1000  # what precedes was yielded


def test_corrupt_bytes_inside_a_ulog_are_skipped_and_said(reallogs, tmp_path, dialect):
    """ULog has no checksums and field logs carry bit rot (the fmuv6xrt log of the corpus has a
    corrupt msg_id and two corrupt headers): the reader skips to where whole messages frame
    again, as pyulog does, says where in the log's notes, and reads on to the end."""
    data = bytearray((reallogs / PX4_HOVER).read_bytes())
    whole = _read(reallogs / PX4_HOVER, dialect)
    at = _message_start_near(bytes(data), 0.5, "ulog")
    data[at : at + 3] = b"\x00\x00\x00"
    path = tmp_path / "bad.ulg"
    path.write_bytes(bytes(data))
    log = open_flight_log(path, dialect)
    got = list(log)  # no LogError: the rest of the file is whole
    assert len(log.notes) == 1
    assert re.match(rf"byte {at}: not a ULog message \(type 0x00, size 0\); corrupt: skipped "
                    r"\d+ bytes, the framing resumes at byte \d+", log.notes[0])  # fmt: skip
    imu = [m.time_usec for _, m in got if m.get_type() == "HIGHRES_IMU"]
    imu_whole = [m.time_usec for _, m in whole if m.get_type() == "HIGHRES_IMU"]
    # one message lost (a few, at most, of one topic), everything after it read
    assert len(imu_whole) - 3 <= len(imu) <= len(imu_whole)
    assert imu[-1] == imu_whole[-1] and set(imu) <= set(imu_whole)


def msg_id_bytes(msg_id: int | None) -> bytes:
    return b"" if msg_id is None else msg_id.to_bytes(2, "little")


def _ulog_data_message(data: bytes, topic: str, fraction: float) -> int:
    """Offset of the first data message ('D') of ``topic`` after ``fraction`` of a ULog."""
    pos, msg_id = 16, None
    while pos < len(data):
        size, kind = data[pos] | data[pos + 1] << 8, data[pos + 2]
        body = data[pos + 3 : pos + 3 + size]
        if kind == ord("A") and body[3:].decode() == topic and body[0] == 0:
            msg_id = int.from_bytes(body[1:3], "little")
        elif kind == ord("D") and pos > len(data) * fraction and body[:2] == msg_id_bytes(msg_id):
            return pos
        pos += 3 + size
    raise AssertionError(f"no {topic} data")


def _dataflash_message(data: bytes, name: bytes, fraction: float) -> tuple[int, int]:
    """(offset, FMT offset) of the first ``name`` message after ``fraction`` of a log."""
    lengths, types, pos = {0x80: 89}, {}, 0
    while pos < len(data):
        kind = data[pos + 2]
        if kind == 0x80:
            lengths[data[pos + 3]] = data[pos + 4]
            types[data[pos + 5 : pos + 9].rstrip(b"\0")] = (data[pos + 3], pos)
        elif kind == types.get(name, (None,))[0] and pos > len(data) * fraction:
            return pos, types[name][1]
        pos += lengths[kind]
    raise AssertionError(f"no {name!r}")


def test_a_corrupt_time_stamp_stops_the_log_before_it(reallogs, tmp_path, dialect):
    """Neither format has checksums: a corrupt time stamp is found by its topic's order."""
    whole = _read(reallogs / PX4_HOVER, dialect)
    data = bytearray((reallogs / PX4_HOVER).read_bytes())
    at = _ulog_data_message(bytes(data), "sensor_combined", 0.5)
    data[at + 5 : at + 13] = (2**62).to_bytes(8, "little")  # its time stamp: 146 000 years
    path = tmp_path / "bad-time.ulg"
    path.write_bytes(bytes(data))
    got = []
    with pytest.raises(LogError, match=r"bad-time\.ulg: sensor_combined sample \d+: time stamp "
                                       r"\d+ µs after \d+ µs; corrupt"):  # fmt: skip
        for t, _ in open_flight_log(path, dialect):
            got.append(t)
    assert 0.3 * len(whole) < len(got) < 0.7 * len(whole) and max(got) < 2**40
    data = bytearray((reallogs / AP_NEW).read_bytes())
    at, _ = _dataflash_message(bytes(data), b"IMU", 0.5)
    data[at + 3 : at + 11] = (2**62).to_bytes(8, "little")  # TimeUS, the first field
    path = tmp_path / "bad-time.bin"
    path.write_bytes(bytes(data))
    with pytest.raises(LogError, match=rf"bad-time\.bin: byte {at}: IMU time stamp \d+ µs after"):
        list(open_flight_log(path, dialect))
    # a FMT whose format is not DataFlash's
    data = bytearray((reallogs / AP_NEW).read_bytes())
    _, fmt_at = _dataflash_message(bytes(data), b"ATT", 0.0)
    data[fmt_at + 9] = ord("!")
    path = tmp_path / "bad-fmt.bin"
    path.write_bytes(bytes(data))
    with pytest.raises(LogError, match=rf"byte {fmt_at}: a FMT message that does not parse "
                                       r"\(ATT: format character '!'\)"):  # fmt: skip
        list(open_flight_log(path, dialect))


def test_not_a_log_is_one_line_naming_the_formats(tmp_path, dialect, reallogs):
    rng = np.random.default_rng(7)
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(LogError, match=r"junk\.ulg: byte 0: not a flight log .* PX4 ULog"):
        list(open_flight_log(junk, dialect))
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match="starts empty"):
        list(open_flight_log(empty, dialect))
    header_only = tmp_path / "header.ulg"
    header_only.write_bytes((reallogs / PX4_HOVER).read_bytes()[:10])
    with pytest.raises(LogError, match=r"byte 10: header cut off \(10 of 16 bytes\)"):
        list(open_flight_log(header_only, dialect))


def test_the_framing_walks_find_no_damage_in_whole_logs(reallogs):
    assert ulog_damage((reallogs / PX4_HOVER).read_bytes()) is None
    assert dataflash_damage((reallogs / AP_NEW).read_bytes()) is None


def test_without_pyulog_a_ulog_is_one_line_naming_the_extra(reallogs, dialect, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyulog", None)  # import pyulog now fails
    with pytest.raises(LogError, match=r'needs pyulog: pip install "crp\[logs\]"'):
        list(open_flight_log(reallogs / PX4_AIRBORNE, dialect))


# ----- crp gap's log loader -------------------------------------------------------------------
@pytest.mark.parametrize("name", [PX4_HOVER, AP_OLD])
def test_the_gap_loader_reads_real_ulog_and_dataflash(name, reallogs, dialect, request):
    """What crp gap extracts from a real log: IMU, attitude and position on the autopilot's
    clock (s since boot), NED/FRD. (The corpus has no wall contact: loading, not a diagnosis.)"""
    from sitl.gap.flightlog import from_messages, read_log

    msgs = request.getfixturevalue("px4") if name == PX4_HOVER else _read(reallogs / name, dialect)
    log = read_log(reallogs / name) if name == AP_OLD else from_messages(name, (m for _, m in msgs))
    imu = [m for _, m in msgs if m.get_type() == "HIGHRES_IMU"]
    quat = [m for _, m in msgs if m.get_type() == "ATTITUDE_QUATERNION"]
    pos = [m for _, m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert len(log.imu_t) == len({m.time_usec for m in imu}) > 1000
    assert log.imu_t[0] == pytest.approx(imu[0].time_usec * 1e-6)
    assert np.all(np.diff(log.imu_t) > 0)
    assert len(log.att_t) == len({m.time_boot_ms for m in quat}) > 100
    assert len(log.pos_t) > 100
    assert np.allclose(np.linalg.norm(log.quaternion, axis=1), 1.0, atol=1e-3)
    # the flight spans the same clock in all three streams
    for t in (log.att_t, log.pos_t):
        assert abs(t[0] - log.imu_t[0]) < 2.0 and abs(t[-1] - log.imu_t[-1]) < 2.0
    # on the ground at the start: −g on body z; the estimator's altitude is NED (up = −z)
    assert np.median(log.accel[:50, 2]) == pytest.approx(-G, abs=0.5)
    sig = log.signals(log.imu_t[100:200])
    assert np.isfinite(sig[:, :9]).all()
    assert len(pos) >= len(log.pos_t)


# ----- DataFlash FMT lengths: framed as ArduPilot's own tools frame them ----------------------
def _fmt(type_id: int, length: int, name: str, fmt: str, columns: str) -> bytes:
    """A DataFlash FMT message (0xA3 0x95 0x80; Type, Length, Name[4], Format[16], Columns[64])."""
    return (bytes((0xA3, 0x95, 0x80, type_id, length)) + name.encode().ljust(4, b"\0")
            + fmt.encode().ljust(16, b"\0") + columns.encode().ljust(64, b"\0"))  # fmt: skip


def _dataflash_with_long_bar3() -> tuple[bytes, int]:
    """A small ArduCopter-like log whose BAR3 FMT declares 33 bytes while its format packs 29
    (as ArduCopter 3.4.4 writes it), its BAR3 messages 33 bytes long between IMU and ATT ones;
    and the byte offset of that FMT."""
    import struct

    imu_fmt, att_fmt, bar_fmt = "Qffffff", "Qfff", "QffcfI"  # IMU 35 B, ATT 23 B, BAR3 29 B
    data = _fmt(0x80, 89, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    data += _fmt(1, 35, "IMU", imu_fmt, "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    data += _fmt(2, 23, "ATT", att_fmt, "TimeUS,Roll,Pitch,Yaw")
    bar3_at = len(data)
    data += _fmt(3, 33, "BAR3", bar_fmt, "TimeUS,Alt,Press,Temp,CRt,SMS")
    for k in range(40):
        t = 1_000_000 + 20_000 * k
        data += b"\xa3\x95\x01" + struct.pack("<" + "Q" + "f" * 6, t, 0.0, 0.0, 0.1, 0.0, 0.0,
                                              -9.81)  # fmt: skip
        if k % 2 == 0:
            data += b"\xa3\x95\x02" + struct.pack("<Qfff", t, 1.0, -2.0, 90.0)
        bar = struct.pack("<QffhfI", t, 12.5, 101000.0, 2150, 0.0, k)
        data += b"\xa3\x95\x03" + bar + b"\0" * (33 - 3 - len(bar))  # 33 bytes, as declared
    return data, bar3_at


def test_a_fmt_longer_than_its_format_frames_by_its_declared_length(tmp_path, dialect):
    """ArduCopter 3.4.4's BAR3 FMT declares 33 bytes for a format that packs 29; pymavlink's
    DFReader frames by the declared length and so reads the whole file: so does this reader."""
    data, bar3_at = _dataflash_with_long_bar3()
    assert dataflash_damage(data) is None
    path = tmp_path / "copter344.bin"
    path.write_bytes(data)
    got = list(open_flight_log(path, dialect))  # no LogError: whole to its last byte
    imu = [m for _, m in got if m.get_type() == "HIGHRES_IMU"]
    att = [m for _, m in got if m.get_type() == "ATTITUDE"]
    assert len(imu) == 40 and len(att) == 20  # every message after the long BAR3 ones too
    assert [m.time_usec for m in imu] == [1_000_000 + 20_000 * k for k in range(40)]
    assert imu[-1].zacc == pytest.approx(-9.81) and imu[-1].zgyro == pytest.approx(0.1)
    assert att[-1].yaw == pytest.approx(math.radians(90.0))
    # a FMT that is not one (a bad format character) is still corrupt, and said where
    bad = bytearray(data)
    bad[bar3_at + 3 + 2 + 4] = ord("!")
    assert dataflash_damage(bytes(bad))[0] == bar3_at
