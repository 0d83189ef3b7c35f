"""Telemetry logs (.tlog) as pymavlink, MAVProxy and MAVExplorer read and write them.

A tlog is a sequence of records: an 8-byte big-endian time stamp in microseconds since the Unix
epoch, then one raw MAVLink frame. pymavlink's reader takes the low two bits of the time stamp as
a link number, so they are cleared here as its own logger does.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path


class TlogWriter:
    """Appends frames to a tlog, flushing at least every ``flush_interval`` seconds of wall time,
    so that a crash loses no more than that."""

    def __init__(self, path: str | Path, flush_interval: float = 0.1):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("wb")
        self._interval = flush_interval
        self._last_flush = time.monotonic()
        self.records = 0

    def write(self, usec: int, frame: bytes) -> None:
        self._f.write(struct.pack(">Q", int(usec) & ~3) + frame)
        self.records += 1
        now = time.monotonic()
        if now - self._last_flush >= self._interval:
            self._f.flush()
            self._last_flush = now

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()


class TlogError(ValueError):
    """A tlog that is truncated or corrupt; says where."""


def read_tlog(path: str | Path, dialect):
    """(time stamp µs, parsed message) for every record of a tlog, in order.

    Every record before a damaged one is yielded; then :class:`TlogError` names the file and
    the byte offset of the damage (a truncated last record, as a process killed mid-write
    leaves, included), so that nothing readable is lost and nothing damaged passes silently.
    """
    data = Path(path).read_bytes()
    parser = dialect.MAVLink(None)
    parser.robust_parsing = True
    i = 0
    while i < len(data):
        start = i
        if i + 8 > len(data):
            raise TlogError(f"{path}: byte {start}: truncated record (time stamp cut off)")
        (usec,) = struct.unpack(">Q", data[i : i + 8])
        i += 8
        # A record is one frame: MAVLink 2 (0xFD) or 1 (0xFE) header gives its length.
        magic = data[i] if i < len(data) else None
        if magic == 0xFD and i + 3 <= len(data):
            n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        elif magic == 0xFE and i + 2 <= len(data):
            n = 8 + data[i + 1]
        elif magic is None:
            raise TlogError(f"{path}: byte {start}: truncated record (no frame after its time)")
        elif magic in (0xFD, 0xFE):  # a frame whose header is cut off
            raise TlogError(f"{path}: byte {start}: truncated record (frame header cut off)")
        else:
            raise TlogError(
                f"{path}: byte {i}: not a MAVLink frame (0x{magic:02x}); corrupt, or not a tlog"
            )
        if i + n > len(data):
            raise TlogError(f"{path}: byte {start}: truncated record ({len(data) - i} of {n} "
                            "frame bytes)")  # fmt: skip
        frame = data[i : i + n]
        i += n
        parsed = parser.parse_buffer(frame) or []
        msgs = [m for m in parsed if m.get_type() != "BAD_DATA"]
        bad = [str(getattr(m, "reason", "")) for m in parsed if m.get_type() == "BAD_DATA"]
        if not msgs and not all("unknown" in r.lower() for r in bad):
            # (a message of another dialect is skipped: other tools' tlogs hold them)
            raise TlogError(f"{path}: byte {start}: a record whose frame does not parse "
                            f"({'; '.join(bad) or 'nothing decoded'})")  # fmt: skip
        for msg in msgs:
            yield usec, msg
