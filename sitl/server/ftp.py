"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) as a vehicle with no files answers it.

MAVProxy (1.8.75) asks for ``@PARAM/param.pck`` over FTP on every connect whatever the
vehicle's capabilities say, and falls back to the parameter protocol only when the FTP request
fails: unanswered, that is its time-outs and retries, about 12 s. This SITL serves no files, so
every request is answered at once as an autopilot's FTP server answers for a file it has not:
OpenFileRO, ListDirectory and CalcFileCRC32 with NAK FileNotFound, a read or write with NAK
InvalidSession (nothing is open), TerminateSession and ResetSessions with ACK, anything else
with NAK UnknownCommand. AUTOPILOT_VERSION leaves MAV_PROTOCOL_CAPABILITY_FTP clear, so
QGroundControl does not try.

The payload (MAVLink FTP): seq u16, session u8, opcode u8, size u8, req_opcode u8,
burst_complete u8, padding u8, offset u32, then ``size`` data bytes; a reply's seq is the
request's + 1, its req_opcode the request's opcode.
"""

from __future__ import annotations

import struct

HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, offset
PAYLOAD = 251
# opcodes
TERMINATE, RESET, LIST, OPEN_RO, READ, CREATE, WRITE = 1, 2, 3, 4, 5, 6, 7
REMOVE, MKDIR, RMDIR, OPEN_WO, TRUNCATE, RENAME, CRC32, BURST_READ, LIST_TIME = range(8, 17)
ACK, NAK = 128, 129
# NAK error codes
ERR_INVALID_SESSION, ERR_UNKNOWN_COMMAND, ERR_FILE_NOT_FOUND = 4, 7, 10

_NOT_FOUND = frozenset({LIST, OPEN_RO, CRC32, LIST_TIME, REMOVE, RMDIR, RENAME, OPEN_WO, TRUNCATE})
_NO_SESSION = frozenset({READ, WRITE, BURST_READ})


def reply_payload(request: bytes) -> bytes | None:
    """The reply to one FTP request payload (251 bytes), or None if it is too short to be one."""
    if len(request) < HEADER.size:
        return None
    seq, session, opcode, _size, _req, _burst, _pad, offset = HEADER.unpack_from(request)
    if opcode in (TERMINATE, RESET):
        out, data = ACK, b""
    elif opcode in _NOT_FOUND:
        out, data = NAK, bytes([ERR_FILE_NOT_FOUND])
    elif opcode in _NO_SESSION:
        out, data = NAK, bytes([ERR_INVALID_SESSION])
    else:  # CreateFile, CreateDirectory and what this server does not know
        out, data = NAK, bytes([ERR_UNKNOWN_COMMAND])
    head = HEADER.pack((seq + 1) & 0xFFFF, session, out, len(data), opcode, 0, 0, offset)
    return (head + data).ljust(PAYLOAD, b"\0")


def handle(server, msg) -> None:
    """FILE_TRANSFER_PROTOCOL addressed to the autopilot: answer it (to its sender)."""
    reply = reply_payload(bytes(msg.payload))
    if reply is None:
        server.dropped["FTP request too short"] += 1
        return
    to = (msg.get_srcSystem(), msg.get_srcComponent())
    server.send(server.mav.file_transfer_protocol_encode(0, *to, reply))
