"""Stream health: the rates and gaps of the IMU and attitude streams, and the samples' fate.

(5.2)'s detection timing and §5.3.1's indicator times assume 200 Hz samples: at 25 Hz a wall
contact is over between two samples, and the 8 ms and 12 ms indicators fall on the same one.
The rates are measured on the autopilot's own time stamps (µs), so a replayed log is judged as
the live flight was.

A stream's rate is one over the **median** interval of its last ``window`` seconds (at least
``window`` s of samples): lost datagrams are a few long intervals and leave the median where it
was (a lossy link delays detection, it does not defeat it: see ``sitl.studies.link_faults``),
and a few short ones (a 20 Hz stream with one 5 ms pair, a burst after a stall) cannot pass a
slow stream for a fast one, which the shortest interval did. The rate is **hysteretic**: a
stream passes once its window is full and its rate is at least ``min_rate``, and fails again
only below ``min_rate × (1 − hysteresis)``, so a stream that hovers at the limit does not flap
detection on and off. A stream too slow is said before its window is full (from the second
sample: a 25 Hz stream is refused 40 ms after its first sample); it never passes before.

The detector is **settled** once the IMU stream has run ``settle`` s without a gap longer than
``restart_after`` (the robust detector's recent mean starts afresh after such a gap,
``crp_onboard.identification``): a companion (re)started in flight, or an IMU that stalled,
does not arm detection on its first samples. The largest interval seen is kept as the gap.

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
from bisect import bisect_left, insort
from collections import Counter, deque

BEFORE_ATTITUDE = "before first attitude"
STALE_ATTITUDE = "stale attitude"
WRONG_SOURCE = "wrong system/component"
REPEATED = "repeated or older"
NON_FINITE = "non-finite"
MAX_WINDOW_SAMPLES = 4096  # time stamps kept per stream at most (a 4 kHz stream's second)


class _Rate:
    """The rate a stream of time stamps (µs) is sent at: one over the median interval of its
    last ``window_us`` (see the module docstring), and whether it passes ``min_rate``. The
    window's intervals are also kept sorted (insertion and removal by bisection), so that the
    median costs a look-up per sample, not a sort."""

    def __init__(self, window_us: int, min_rate_hz: float, hysteresis: float):
        self.window_us = window_us
        self.on_hz = min_rate_hz
        self.off_hz = min_rate_hz * (1.0 - hysteresis)
        self.times: deque[int] = deque()
        self._intervals: deque[int] = deque()  # between consecutive self.times
        self._sorted: list[int] = []  # the same intervals, sorted
        self.last: int | None = None
        self.max_gap_us = 0
        self.count = 0
        self.ok = False  # passes: window full and fast enough (hysteretic)

    def add(self, t_usec: int) -> None:
        last = self.last
        if last is not None and t_usec <= last:
            return  # a repeat: not a new sample of the stream
        self.last = t_usec
        self.count += 1
        times = self.times
        times.append(t_usec)
        if last is not None:
            dt = t_usec - last
            if dt > self.max_gap_us:
                self.max_gap_us = dt
            self._intervals.append(dt)
            insort(self._sorted, dt)
        # keep the fewest oldest samples that still span the window
        while len(times) > 2 and (times[1] <= t_usec - self.window_us
                                  or len(times) > MAX_WINDOW_SAMPLES):  # fmt: skip
            times.popleft()
            old = self._intervals.popleft()
            del self._sorted[bisect_left(self._sorted, old)]

    @property
    def full(self) -> bool:
        """The samples kept span the whole window."""
        return len(self.times) > 1 and self.times[-1] - self.times[0] >= self.window_us

    @property
    def hz(self) -> float:
        ivs = self._sorted
        n = len(ivs)
        if n == 0:
            return math.nan
        mid = ivs[n // 2] if n % 2 else 0.5 * (ivs[n // 2 - 1] + ivs[n // 2])
        return 1e6 / mid

    def judge(self) -> bool:
        """Update and return :attr:`ok` (the hysteresis of the module docstring)."""
        hz = self.hz
        if self.ok:
            self.ok = not hz < self.off_hz
        else:
            self.ok = self.full and hz >= self.on_hz
        return self.ok


class StreamHealth:
    """Feed :meth:`imu` and :meth:`attitude` with time stamps; :meth:`problem` says what is
    wrong with the streams for detection, or None."""

    def __init__(self, min_rate_hz: float = 150.0, window_s: float = 1.0,
                 hysteresis: float = 0.2, settle_s: float = 1.0,
                 restart_after_s: float = 0.25):  # fmt: skip
        self.min_rate_hz = min_rate_hz
        window_us = round(window_s * 1e6)
        self._settling = f"settling, {max(window_s, settle_s):g} s of samples first"
        self._imu = _Rate(window_us, min_rate_hz, hysteresis)
        self._att = _Rate(window_us, min_rate_hz, hysteresis)
        self.settle_us = round(settle_s * 1e6)
        self.restart_after_us = round(restart_after_s * 1e6)
        self._run_start: int | None = None  # µs: the unbroken IMU run began here
        self.samples_used = 0
        self.dropped: Counter[str] = Counter()

    def imu(self, t_usec: int) -> None:
        last = self._imu.last
        if last is None or t_usec - last > self.restart_after_us:
            self._run_start = t_usec  # first sample, or the stream stalled: settle again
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

    @property
    def settled_us(self) -> int:
        """µs of unbroken IMU samples so far."""
        if self._run_start is None or self._imu.last is None:
            return 0
        return self._imu.last - self._run_start

    def slow(self) -> list[str]:
        """The streams measured below the rate ("IMU", "attitude"), each once its rate fails
        (see :meth:`problem`)."""
        out = []
        for name, r in (("IMU", self._imu), ("attitude", self._att)):
            if not r.ok and r.hz < r.on_hz:  # (NaN, under two samples, is not below)
                out.append(name)
        return out

    def problem(self) -> str | None:
        """Why the streams do not support detection now, or None."""
        imu, att = self._imu, self._att
        imu_ok, att_ok = imu.judge(), att.judge()
        if not imu_ok and imu.hz < imu.on_hz:  # (NaN, one sample so far: judged at the next)
            return f"IMU {imu.hz:.0f} Hz, below {self.min_rate_hz:g} Hz"
        if att.count == 0 and imu.count > 1:
            return "no attitude (ATTITUDE_QUATERNION or ATTITUDE)"
        if not att_ok and att.hz < att.on_hz:
            return f"attitude {att.hz:.0f} Hz, below {self.min_rate_hz:g} Hz"
        if self.settled_us < self.settle_us or not (imu_ok and att_ok):
            # (not yet a whole rate window of either stream, or not yet settled; one wording,
            # so that it is said once)
            return self._settling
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
