"""bridge.framing against pymavlink's own parser: the same messages, fields and bytes."""

from __future__ import annotations

import math

import numpy as np

from bridge.dialect import load as load_dialect
from bridge.framing import Frame, FrameStream, encode, read_frames
from bridge.tlog import read_tlog
from sitl.studies.flight import fly

DIALECT = load_dialect()
ALL = set(DIALECT.mavlink_map)


def _same(a, b) -> bool:
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def test_a_recorded_flight_reads_as_pymavlink_reads_it(tmp_path):
    tlog = tmp_path / "f.tlog"
    fly("fig3-5", 0.5, companion="inprocess", tlog=str(tlog), noise=True)
    frames = [m.get_msgbuf() for _, m in read_tlog(tlog, DIALECT)]
    data = b"".join(bytes(f) for f in frames[:400])
    ours = read_frames(DIALECT.MAVLink(None), DIALECT, data, ALL)
    reference = DIALECT.MAVLink(None).parse_buffer(data)
    assert len(ours) == len(reference) == 400
    for m, r in zip(ours, reference, strict=True):
        assert m.get_type() == r.get_type() and bytes(m.get_msgbuf()) == bytes(r.get_msgbuf())
        assert (m.get_srcSystem(), m.get_srcComponent()) == (r.get_srcSystem(),
                                                             r.get_srcComponent())  # fmt: skip
        for name in r.get_fieldnames():
            assert _same(getattr(m, name), getattr(r, name)), (r.get_type(), name)
    # ids not wanted come back undecoded, but whole and checked
    few = read_frames(DIALECT.MAVLink(None), DIALECT, data, {DIALECT.MAVLINK_MSG_ID_HEARTBEAT})
    assert [type(m) is Frame for m in few] == [m.get_type() != "HEARTBEAT" for m in reference]


def test_trimmed_payloads_mavlink1_and_damage_fall_back_to_the_robust_parser():
    mav = DIALECT.MAVLink(None, srcSystem=3, srcComponent=1)
    zeros = mav.highres_imu_encode(7, 0.0, 0.0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    imu = zeros.pack(mav)  # MAVLink 2 drops the trailing zero bytes of the payload
    assert len(imu) < 12 + DIALECT.MAVLink_highres_imu_message.unpacker.size
    v1 = DIALECT.MAVLink(None, srcSystem=3, srcComponent=1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    heartbeat = DIALECT.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(v1, force_mavlink1=True)
    assert heartbeat[0] == 0xFE
    bad = bytearray(imu)
    bad[-1] ^= 0xFF  # CRC
    parser = DIALECT.MAVLink(None)
    parser.robust_parsing = True
    got = read_frames(parser, DIALECT, imu + heartbeat + bytes(bad) + imu, ALL)
    kinds = [m.get_type() for m in got]
    assert kinds == ["HIGHRES_IMU", "HEARTBEAT", "BAD_DATA", "HIGHRES_IMU"]
    assert got[0].zacc == np.float32(-9.8) and got[0].time_usec == 7 and got[0].xacc == 0.0
    assert got[1].get_srcSystem() == 3 and got[1].autopilot == 12


def test_the_pure_python_crc_fallback_matches_fastcrc():
    from bridge.framing import _crc16_python

    fastcrc = __import__("pytest").importorskip("fastcrc")
    rng = np.random.default_rng(1)
    crc = _crc16_python(DIALECT)
    for n in (1, 7, 60, 255):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert crc(data, 0xFFFF) == fastcrc.crc16.mcrf4xx(data, 0xFFFF)
        assert crc(b"\x2a", crc(data, 0xFFFF)) == fastcrc.crc16.mcrf4xx(b"\x2a",
                                                   fastcrc.crc16.mcrf4xx(data, 0xFFFF))  # fmt: skip


class _Capture:
    def __init__(self):
        self.data = bytearray()

    def write(self, buf: bytes) -> None:
        self.data += buf


def test_encode_frames_as_pymavlink_sends_and_numbers_every_frame(tmp_path):
    tlog = tmp_path / "f.tlog"
    fly("fig3-5", 0.3, companion="inprocess", tlog=str(tlog))
    messages = [m for _, m in read_tlog(tlog, DIALECT)]
    kinds = {m.get_type() for m in messages}
    assert {"NAMED_VALUE_FLOAT", "STATUSTEXT", "SET_ATTITUDE_TARGET", "CRP_STATUS"} <= kinds
    sender = DIALECT.MAVLink(_Capture(), srcSystem=1, srcComponent=191)
    ours = DIALECT.MAVLink(None, srcSystem=1, srcComponent=191)
    for m in messages:
        before = len(sender.file.data)
        sender.send(m)  # pymavlink's own framing and sequence numbering
        copy = type(m).__new__(type(m))
        copy.__dict__.update(m.__dict__)
        assert encode(copy, ours) == bytes(sender.file.data[before:]), m.get_type()
        # and the message knows what it was sent as, as pymavlink's pack leaves it
        assert (copy.get_srcSystem(), copy.get_srcComponent(), copy.get_seq()) == (
            m.get_srcSystem(), m.get_srcComponent(), m.get_seq())  # fmt: skip
        assert copy.get_msgbuf() == m.get_msgbuf() and copy.get_crc() == m.get_crc()
    assert ours.seq == sender.seq == len(messages) % 256


def test_encode_keeps_pymavlinks_frame_at_the_edges_and_signs_as_pymavlink_does():
    ours = DIALECT.MAVLink(None, srcSystem=2, srcComponent=191)
    ref = DIALECT.MAVLink(_Capture(), srcSystem=2, srcComponent=191)
    # an all-zero payload keeps one byte; a message is packed again, as pymavlink packs it
    for make in (lambda m: m.crp_status_encode(0, 0.0, [0.0, 0.0, 0.0], 0, 0),
                 lambda m: m.named_value_float_encode(0, b"crp_flag", 0.0),
                 lambda m: m.heartbeat_encode(18, 8, 0, 0, 4)):  # fmt: skip
        mine, theirs = make(ours), make(ref)
        before = len(ref.file.data)
        ref.send(theirs)
        assert encode(mine, ours) == bytes(ref.file.data[before:])
        assert bytes(mine.get_msgbuf())[0] == 0xFD and mine.get_payload() == theirs.get_payload()
        assert mine.pack(ours) == theirs.pack(ref)  # the payload-only hook is gone again
    assert len(ours.crp_status_encode(0, 0.0, [0.0] * 3, 0, 0).pack(ours)) == 12 + 1
    # signed: pymavlink's own framing, signature and timestamp
    key = bytes(range(32))
    for m in (ours, ref):
        m.signing.secret_key, m.signing.sign_outgoing, m.signing.link_id = key, True, 1
        m.signing.timestamp = 1_000_000
    before = len(ref.file.data)
    ref.send(ref.crp_status_encode(5, 0.5, [1.0, 0.0, 0.0], 1, 2))
    signed = encode(ours.crp_status_encode(5, 0.5, [1.0, 0.0, 0.0], 1, 2), ours)
    assert signed == bytes(ref.file.data[before:]) and signed[2] & 0x01  # MAVLINK_IFLAG_SIGNED
    assert ours.signing.timestamp == ref.signing.timestamp


def test_the_sitl_and_the_companion_number_their_frames_as_a_client_counts_them(tmp_path):
    """pymavlink's loss accounting (what MAVProxy's link stats show) over a recorded flight:
    every sender's sequence numbers run on with no gap."""
    from pymavlink import mavutil

    tlog = tmp_path / "f.tlog"
    fly("fig3-5", 0.5, companion="inprocess", tlog=str(tlog))
    conn = mavutil.mavlogfile(str(tlog))  # a tlog read in one pass
    conn.mav = DIALECT.MAVLink(conn)  # the crp dialect, so that CRP_STATUS is known
    conn.mav.robust_parsing = True
    count = 0
    while conn.recv_match(blocking=False) is not None:
        count += 1
    assert count > 500
    assert conn.mav_loss == 0


def test_a_serial_stream_read_in_pieces_reads_as_pymavlink_reads_it(tmp_path):
    """A serial port's reads end anywhere: frames split between reads, and bad bytes."""
    tlog = tmp_path / "f.tlog"
    fly("fig3-5", 0.3, companion="inprocess", tlog=str(tlog))
    data = b"".join(bytes(m.get_msgbuf()) for _, m in read_tlog(tlog, DIALECT))
    cut = len(data) // 2
    damaged = data[:cut] + b"\x00\xfd\x09garbage" + data[cut:]  # noise, and a false magic
    rng = np.random.default_rng(3)
    for stream in (data, damaged):
        whole = DIALECT.MAVLink(None)
        whole.robust_parsing = True
        reference = [m for m in whole.parse_buffer(stream) or [] if m.get_type() != "BAD_DATA"]
        parser = DIALECT.MAVLink(None)
        parser.robust_parsing = True
        reader = FrameStream(parser, DIALECT)
        wanted = {DIALECT.MAVLINK_MSG_ID_HIGHRES_IMU, DIALECT.MAVLINK_MSG_ID_HEARTBEAT}
        got, i = [], 0
        while i < len(stream):
            n = int(rng.integers(1, 200))
            got += [m for m in reader.read(stream[i : i + n], wanted) if m.get_type() != "BAD_DATA"]
            i += n
        assert [bytes(m.get_msgbuf()) for m in got] == [bytes(m.get_msgbuf()) for m in reference]
        imu = [(m, r) for m, r in zip(got, reference, strict=True) if r.get_type() == "HIGHRES_IMU"]
        assert imu and all(m.xacc == r.xacc and m.time_usec == r.time_usec for m, r in imu)
        # after the damage the stream is back on the fast way: the last frames undecoded
        assert type(got[-1]) is Frame or got[-1].get_type() in ("HIGHRES_IMU", "HEARTBEAT")
        assert sum(type(m) is Frame for m in got[-50:]) > 20


def test_after_bad_bytes_the_stream_takes_its_partial_frame_back():
    mav = DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [encode(mav.highres_imu_encode(t, 0.0, 0.0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
                     mav) for t in (1, 2, 3)]  # fmt: skip
    parser = DIALECT.MAVLink(None)
    parser.robust_parsing = True
    reader = FrameStream(parser, DIALECT)
    wanted = {DIALECT.MAVLINK_MSG_ID_HIGHRES_IMU}
    # bad bytes, a whole frame, and the start of the next: pymavlink resynchronizes and holds
    # the start; the reader takes it back, so the next read is walked here again
    got = reader.read(b"\x00garbage" + frames[0] + frames[1][:7], wanted)
    assert [m.get_type() for m in got if m.get_type() != "BAD_DATA"] == ["HIGHRES_IMU"]
    assert parser.buf_len() == 0 and reader.carry == frames[1][:7]
    got = reader.read(frames[1][7:] + frames[2], wanted)
    assert [m.time_usec for m in got] == [2, 3] and all(type(m) is not Frame for m in got)
    assert all(m.__class__.__name__ == "Decoded" for m in got)  # decoded here, not by pymavlink


def test_decode_frames_gives_pymavlinks_own_messages_and_falls_back_on_damage(tmp_path):
    """decode_frames (an in-process link's replies): pymavlink's message objects, field for
    field and byte for byte as parse_buffer gives them; damage goes to the robust parser."""
    from bridge.framing import decode_frames

    tlog = tmp_path / "f.tlog"
    fly("fig3-5", 0.3, companion="inprocess", tlog=str(tlog), noise=True)
    frames = [bytes(m.get_msgbuf()) for _, m in read_tlog(tlog, DIALECT)][:300]
    bad = bytearray(frames[5])
    bad[-1] ^= 0xFF  # CRC
    for data in (b"".join(frames), b"".join(frames[:5]) + bytes(bad) + b"".join(frames[6:])):
        ref_parser, parser = DIALECT.MAVLink(None), DIALECT.MAVLink(None)
        ref_parser.robust_parsing = parser.robust_parsing = True
        ours = decode_frames(parser, DIALECT, data)
        reference = ref_parser.parse_buffer(data)
        assert [type(m) for m in ours] == [type(r) for r in reference]
        assert len(ours) == len(reference) >= 299
        for m, r in zip(ours, reference, strict=True):
            assert bytes(m.get_msgbuf()) == bytes(r.get_msgbuf())
            if r.get_type() != "BAD_DATA":
                assert m.to_dict() == r.to_dict() or _same(
                    [getattr(m, n) for n in r.get_fieldnames()],
                    [getattr(r, n) for n in r.get_fieldnames()],
                )
