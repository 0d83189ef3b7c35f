"""Stream health: the rates and gaps of the IMU and attitude streams, and the samples' fate.

(5.2)'s detection timing and §5.3.1's indicator times assume 200 Hz samples: at 25 Hz a wall
contact is over between two samples, and the 8 ms and 12 ms indicators fall on the same one.
The rates are measured on the autopilot's own time stamps (µs), so a replayed log is judged as
the live flight was. A stream's rate is the rate it is sent at: one over the shortest of its
last ``window`` intervals, so that lost datagrams show as gaps, not as a slower stream (a lossy
link delays detection, it does not defeat it: see ``sitl.studies.link_faults``). It is judged
from the second sample on: a stream sent at 25 Hz is refused 40 ms after its first sample,
which alone is given the benefit of the doubt (a collision preset starts at the wall). The
largest interval seen is kept as the gap.

Counters, for the console and for replay summaries (attribute names are the interface):

* ``imu_received``: HIGHRES_IMU messages accepted from the autopilot;
* ``samples_used``: paired samples that went through the pipeline;
* ``dropped``: by reason: ``"before first attitude"``, ``"stale attitude"``,
  ``"wrong system/component"``, ``"repeated or older"``, ``"non-finite"``;
* ``imu_rate_hz``, ``attitude_rate_hz`` (NaN until two samples), ``max_imu_gap_us``,
  ``max_attitude_gap_us`` (largest interval seen), ``attitude_received``.
"""

from __future__ import annotations

import math
from collections import Counter, deque

BEFORE_ATTITUDE = "before first attitude"
STALE_ATTITUDE = "stale attitude"
WRONG_SOURCE = "wrong system/component"
REPEATED = "repeated or older"
NON_FINITE = "non-finite"


class _Rate:
    """The rate a stream of time stamps (µs) is sent at: one over the shortest of its last
    ``window`` intervals."""

    def __init__(self, window: int):
        self.intervals: deque[int] = deque(maxlen=window)
        self.last: int | None = None
        self.max_gap_us = 0
        self.count = 0
        self._shortest = 0  # µs, of the intervals in the window (0: none yet)

    def add(self, t_usec: int) -> None:
        last = self.last
        if last is not None and t_usec <= last:
            return  # a repeat: not a new sample of the stream
        self.last = t_usec
        self.count += 1
        if last is None:
            return
        dt = t_usec - last
        if dt > self.max_gap_us:
            self.max_gap_us = dt
        ivs = self.intervals
        leaving = ivs[0] if len(ivs) == ivs.maxlen else None
        ivs.append(dt)
        if dt < self._shortest or not self._shortest:
            self._shortest = dt
        elif leaving == self._shortest:  # the shortest left the window: look again
            self._shortest = min(ivs)

    @property
    def hz(self) -> float:
        return 1e6 / self._shortest if self._shortest else math.nan


class StreamHealth:
    """Feed :meth:`imu` and :meth:`attitude` with time stamps; :meth:`problem` says what is
    wrong with the streams for detection, or None."""

    def __init__(self, min_rate_hz: float = 150.0, window: int = 20):
        self.min_rate_hz = min_rate_hz
        self._imu = _Rate(window)
        self._att = _Rate(window)
        self.samples_used = 0
        self.dropped: Counter[str] = Counter()

    def imu(self, t_usec: int) -> None:
        self._imu.add(t_usec)

    def attitude(self, t_usec: int) -> None:
        self._att.add(t_usec)

    @property
    def imu_received(self) -> int:
        return self._imu.count

    @property
    def attitude_received(self) -> int:
        return self._att.count

    @property
    def imu_rate_hz(self) -> float:
        return self._imu.hz

    @property
    def attitude_rate_hz(self) -> float:
        return self._att.hz

    @property
    def max_imu_gap_us(self) -> int:
        return self._imu.max_gap_us

    @property
    def max_attitude_gap_us(self) -> int:
        return self._att.max_gap_us

    def problem(self) -> str | None:
        """Why the streams do not support detection now, or None."""
        imu = self._imu.hz
        if imu < self.min_rate_hz:  # (NaN, one sample so far, is not below: judged at the next)
            return f"IMU {imu:.0f} Hz, below {self.min_rate_hz:g} Hz"
        if self._att.count == 0 and self._imu.count > 1:
            return "no attitude (ATTITUDE_QUATERNION or ATTITUDE)"
        att = self._att.hz
        if not math.isnan(att) and att < self.min_rate_hz:
            return f"attitude {att:.0f} Hz, below {self.min_rate_hz:g} Hz"
        return None

    def summary(self) -> dict:
        """The counters and rates as plain values (for replay's summary and the console)."""
        return {
            "imu_received": self.imu_received,
            "attitude_received": self.attitude_received,
            "samples_used": self.samples_used,
            "dropped": dict(self.dropped),
            "imu_rate_hz": self.imu_rate_hz,
            "attitude_rate_hz": self.attitude_rate_hz,
            "max_imu_gap_ms": self.max_imu_gap_us / 1000.0,
            "max_attitude_gap_ms": self.max_attitude_gap_us / 1000.0,
        }
