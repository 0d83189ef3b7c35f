"""Whole MAVLink datagrams to messages, decoding only the messages the reader uses.

pymavlink's parser takes a byte stream a frame at a time and decodes every message; at 200 Hz
that is a third of the onboard process's per-sample cost, for telemetry it mostly ignores
(LOCAL_POSITION_NED, SERVO_OUTPUT_RAW, the Euler ATTITUDE once ATTITUDE_QUATERNION flows).
A UDP datagram holds whole frames, so :func:`read_frames` walks its headers directly
(MAVLink 2: magic 0xFD, payload length, incompatibility flags, …, 24-bit id, payload, CRC,
13-byte signature if signed; MAVLink 1: 0xFE, length, sequence, system, component, 8-bit id),
checks every frame's CRC (with its CRC_EXTRA), decodes the messages of :data:`HOT` (the 200 Hz
inputs and the vehicle state: numbers only) itself with the dialect's own struct layout, hands
the other ``wanted`` ids to pymavlink's ``decode``, and returns the rest as :class:`Frame`
undecoded, so that a flight recorder still gets every valid frame byte for byte. Anything
unusual (no magic where a frame should start, a frame running past the datagram, a bad CRC, an
unknown id or incompatibility flag, signing on) goes to pymavlink's robust parser from there on,
which reports it as it always has.

Sending, :func:`encode` frames a message as ``MAVLink.send`` does, without the write, and builds
an unsigned MAVLink 2 frame itself from the payload the generated ``pack`` serializes: the
sender's sequence number advances with every frame (receivers count lost frames from its gaps;
``msg.pack`` alone leaves it where it was).
"""

from __future__ import annotations

import struct
import sys
from collections.abc import Container

V1, V2 = 0xFE, 0xFD
SIGNED = 0x01  # MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = 13


class Frame:
    """A valid frame that was not decoded: enough of a message to be recorded or ignored."""

    __slots__ = ("_buf", "_id", "_src", "_type")

    def __init__(self, buf: bytes, name: str, msg_id: int, system: int, component: int):
        self._buf, self._type, self._id, self._src = buf, name, msg_id, (system, component)

    def get_type(self) -> str:
        return self._type

    def get_msgId(self) -> int:  # noqa: N802 (pymavlink's name)
        return self._id

    def get_msgbuf(self) -> bytes:
        return self._buf

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._src[0]

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._src[1]


class Decoded(Frame):
    """A frame decoded here: its fields as attributes, under pymavlink's names and units."""

    __slots__ = ("__dict__",)


# fixed layouts of numbers (an array field becomes a list): the 200 Hz inputs, and the
# vehicle-state messages that arrive in the same datagrams at 1 to 5 Hz
HOT = ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "ATTITUDE", "HEARTBEAT", "EXTENDED_SYS_STATE",
       "SYS_STATUS", "COMMAND_ACK")  # fmt: skip


def _layout(dialect) -> dict:
    """msg id → (class, the names of the leading scalar fields, [(name, count)] of the fields
    from the first array on) in wire order, for :data:`HOT`."""
    table = {}
    for name in HOT:
        cls = dialect.mavlink_map[getattr(dialect, f"MAVLINK_MSG_ID_{name}")]
        fields = list(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        lead = 0
        while lead < len(fields) and not fields[lead][1]:
            lead += 1
        table[cls.id] = (cls, tuple(f for f, _ in fields[:lead]), fields[lead:])
    return table


def _crc16_of(dialect):
    """CRC-16/MCRF4XX ``crc16(data, crc)``: fastcrc's (as pymavlink uses it) or the dialect's."""
    return getattr(dialect, "mcrf4xx", None) or _crc16_python(dialect)


def _frame_table(dialect) -> dict:
    """msg id → (name, CRC_EXTRA as one byte)."""
    return {i: (cls.msgname, bytes((cls.crc_extra,))) for i, cls in dialect.mavlink_map.items()}


def _decode_hot(data: bytes, i: int, end: int, start: int, length: int, cls, lead, rest,
                system, component):  # fmt: skip
    """The frame ``data[i:end]``, payload at ``start`` from the frame's start, decoded."""
    unpacker = cls.unpacker
    if length >= unpacker.size:
        values = unpacker.unpack_from(data, i + start)
    else:  # MAVLink 2 drops trailing zero bytes of the payload
        payload = data[i + start : i + start + length]
        values = unpacker.unpack(payload + bytes(unpacker.size - length))
    m = Decoded(data[i:end], cls.msgname, cls.id, system, component)
    d = m.__dict__
    d.update(zip(lead, values, strict=False))  # the leading scalars at once
    i = len(lead)
    for name, count in rest:
        if count:
            d[name] = list(values[i : i + count])
            i += count
        else:
            d[name] = values[i]
            i += 1
    return m


def _crc16_python(dialect):
    """CRC-16/MCRF4XX as ``fastcrc.crc16.mcrf4xx(data, crc)`` is called, from the dialect's
    pure-Python x25crc (when fastcrc, which pymavlink uses if present, is not installed)."""

    def crc16(data: bytes, crc: int) -> int:
        c = dialect.x25crc()
        c.crc = crc
        c.accumulate(data)
        return c.crc

    return crc16


def read_frames(parser, dialect, data: bytes, wanted: Container[int]) -> list:
    """The messages of one datagram ``data``, in order (see module docstring). ``parser`` is
    the link's pymavlink parser (robust parsing on), ``dialect`` its generated module."""
    if parser.signing.secret_key is not None or parser.buf_len() > 0:
        return parser.parse_buffer(data) or []
    out, i, _incomplete = _walk(parser, _tables(dialect), data, wanted)
    if i < len(data):
        out += parser.parse_buffer(data[i:]) or []
    return out


class _Everything:
    """A ``wanted`` that holds every id."""

    def __contains__(self, item: object) -> bool:
        return True


_EVERYTHING = _Everything()
_by_pymavlink: dict[int, tuple] = {}


def decode_frames(parser, dialect, data: bytes) -> list:
    """Every message of ``data`` (whole frames, as a datagram or an in-process write holds)
    decoded by pymavlink's own ``decode``, as ``parser.parse_buffer`` returns them, without
    its byte-at-a-time state machine; anything unusual goes to the robust parser from there on,
    as in :func:`read_frames`."""
    if parser.signing.secret_key is not None or parser.buf_len() > 0:
        return parser.parse_buffer(data) or []
    key = id(dialect)
    if key not in _by_pymavlink:
        frames, _hot, crc16 = _tables(dialect)
        _by_pymavlink[key] = (frames, {}, crc16)  # no id decoded here: all go to pymavlink
    out, i, _incomplete = _walk(parser, _by_pymavlink[key], data, _EVERYTHING)
    if i < len(data):
        out += parser.parse_buffer(data[i:]) or []
    return out


class FrameStream:
    """:func:`read_frames` for a byte stream (a serial port), where reads end anywhere: a frame
    split between two reads waits here for its end, so that every whole frame takes the fast
    way. After bad bytes pymavlink's robust parser resynchronizes, as on a datagram; the
    partial frame it is left holding is taken back, so the stream returns to the fast way at
    the next frame."""

    def __init__(self, parser, dialect):
        self.parser = parser
        self.dialect = dialect
        self._tables = _tables(dialect)
        self.carry = b""

    def read(self, data: bytes, wanted: Container[int]) -> list:
        parser = self.parser
        if self.carry:
            data, self.carry = self.carry + data, b""
        if parser.signing.secret_key is not None or parser.buf_len() > 0:
            return parser.parse_buffer(data) or []
        out, i, incomplete = _walk(parser, self._tables, data, wanted)
        if incomplete:
            self.carry = data[i:]
        elif i < len(data):
            out += parser.parse_buffer(data[i:]) or []
            held = parser.buf[parser.buf_index :]
            if held and held[0] in (V1, V2):
                self.carry = bytes(held)
                parser.buf, parser.buf_index = bytearray(), 0
                parser.expected_length = self.dialect.HEADER_LEN_V1 + 2
        return out


_all_tables: dict[int, tuple] = {}


def _tables(dialect) -> tuple:
    """(:func:`_frame_table`, :func:`_layout`, :func:`_crc16_of`) of a dialect, built once."""
    key = id(dialect)
    if key not in _all_tables:
        _all_tables[key] = (_frame_table(dialect), _layout(dialect), _crc16_of(dialect))
    return _all_tables[key]


def _walk(parser, tables: tuple, data: bytes, wanted: Container[int]) -> tuple[list, int, bool]:
    """The whole frames from the start of ``data``: (messages, where it stopped, whether it
    stopped at a frame that ``data`` holds only the start of); ``tables``: :func:`_tables`."""
    frames, hot, crc16 = tables
    out: list = []
    append = out.append
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic == V2:
            if n - i < 12:
                return out, i, True
            flags = data[i + 2]
            if flags & ~SIGNED:
                break
            length = data[i + 1]
            end = i + 12 + length + (SIGNATURE_LEN if flags & SIGNED else 0)
            msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            system, component = data[i + 5], data[i + 6]
            crc_at, start = i + 10 + length, 10
        elif magic == V1:
            if n - i < 8:
                return out, i, True
            length = data[i + 1]
            end = i + 8 + length
            msg_id, system, component = data[i + 5], data[i + 3], data[i + 4]
            crc_at, start = end - 2, 6
        else:
            break
        if end > n:
            return out, i, True
        known = frames.get(msg_id)
        if known is None:
            break  # an id this dialect does not have: the robust parser reports it
        name, extra = known
        crc = crc16(extra, crc16(data[i + 1 : crc_at], 0xFFFF))
        if crc != data[crc_at] | data[crc_at + 1] << 8:
            break
        if msg_id not in wanted:
            append(Frame(data[i:end], name, msg_id, system, component))
        elif msg_id in hot:
            append(_decode_hot(data, i, end, start, length, *hot[msg_id], system, component))
        else:
            try:
                append(parser.decode(bytearray(data[i:end])))
            except Exception:  # pymavlink's MAVError and struct errors
                break  # let the robust parser say what is wrong with it
        i = end
    return out, i, False


# ----- sending --------------------------------------------------------------------------------
_V2_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id
_CRC = struct.Struct("<H")
_v2_crc16s: dict[type, object] = {}  # message class → its dialect's CRC, None if not MAVLink 2


def encode(msg, mav) -> bytes:
    """``msg`` framed as ``mav`` sends it (``MAVLink.send`` without the write): ``mav.seq`` and
    its counters advance with every frame.

    An unsigned MAVLink 2 frame is built here from the payload the message's own generated
    ``pack`` produces: pymavlink's ``_pack`` spends most of its time building a header object
    and a bytearray a byte at a time, which at 200 Hz is a tenth of the companion's per-sample
    cost. The frame, and what the message keeps of it (``get_msgbuf``, ``get_header``, its CRC),
    are pymavlink's byte for byte (``tests/test_framing.py``). Signing, and a MAVLink 1
    dialect, take pymavlink's way."""
    cls = type(msg)
    if cls not in _v2_crc16s:
        dialect = sys.modules[cls.__module__]
        v2 = getattr(dialect, "WIRE_PROTOCOL_VERSION", None) == "2.0"
        _v2_crc16s[cls] = _tables(dialect)[2] if v2 else None
    crc16 = _v2_crc16s[cls]
    if crc16 is not None and not mav.signing.sign_outgoing:
        buf = _pack_v2(msg, mav, crc16)
    else:
        buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    mav.total_packets_sent += 1
    mav.total_bytes_sent += len(buf)
    return buf


def _payload_only(mav, crc_extra: int, payload: bytes, force_mavlink1: bool = False) -> bytes:
    return payload


def _pack_v2(msg, mav, crc16) -> bytes:
    """An unsigned MAVLink 2 frame of ``msg`` as pymavlink's ``MAVLink_message._pack`` builds
    it, with the same state left on the message; ``crc16``: its dialect's (:func:`_crc16_of`)."""
    # The generated pack() serializes the fields and hands the payload to self._pack: shadowed
    # for this one call, it returns the payload instead of framing it.
    msg._pack = _payload_only
    try:
        payload = msg.pack(mav)
    finally:
        del msg._pack
    # MAVLink 2 drops the payload's trailing zero bytes, keeping at least one
    payload = payload.rstrip(b"\0") or payload[:1]
    h = msg._header
    h.mlen, h.seq, h.srcSystem, h.srcComponent = (
        len(payload),
        mav.seq,
        mav.srcSystem,
        mav.srcComponent,
    )
    h.incompat_flags = h.compat_flags = 0
    head = _V2_HEADER.pack(V2, h.mlen, 0, 0, h.seq, h.srcSystem, h.srcComponent,
                           h.msgId & 0xFFFF, h.msgId >> 16)  # fmt: skip
    crc = crc16(bytes((msg.crc_extra,)), crc16(head[1:] + payload, 0xFFFF))
    frame = head + payload + _CRC.pack(crc)
    msg._payload, msg._crc, msg._msgbuf = payload, crc, bytearray(frame)
    return frame
