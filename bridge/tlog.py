"""Telemetry logs (.tlog) as pymavlink, MAVProxy and MAVExplorer read them.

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
