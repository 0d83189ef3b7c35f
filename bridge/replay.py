"""``crp replay``: feed a logged flight through the onboard process, offline, and say what it used.

Reads any flight log (PX4 ULog, ArduPilot DataFlash, MAVLink tlog: :mod:`bridge.flightlog`),
keeps the messages the autopilot sent (not the companion's own, so a tlog recorded by ``crp
onboard`` or by the SITL replays as well as a ground station's), passes them to
:class:`bridge.companion.OnboardCore` in log order, and writes its outputs to a new tlog, each
stamped with the time stamp of the input record that caused it. Nothing depends on the wall
clock: the same input log gives the same output frames, byte for byte. ``--realtime`` paces the
input at the log's own time stamps (for watching a ground station), otherwise it runs as fast
as it can.

A log whose attitude is recorded slower than its IMU (PX4 and ArduPilot logs, 10-20 Hz against
up to 222 Hz) gives the pipeline, at each IMU stamp, the logged attitude carried there with the
logged gyro (:class:`AttitudeFeed`, :mod:`crp_onboard.gyro_attitude`; on by default,
``--no-reconstruct`` turns it off), and the summary says so.

At the end it prints a summary of the log (:class:`ReplaySummary`; ``--json PATH`` also writes it
as JSON): the autopilot, the IMU and attitude streams (median rate, largest gap, number of gaps),
the attitude used, the samples the pipeline used and those it dropped and why, the samples that
reached it while detection was not armed and why (e.g. an IMU below the rate detection needs),
the samples the detector evaluated, the commands and setpoints sent, and each detection with
its flight phase and its events timed from that detection, all on the autopilot's clock. A
damaged log is replayed up to the damage and its summary printed; then the damage is reported
(exit status 1); corrupt bytes the ULog reader skipped are listed, and the replay goes on.
"""

from __future__ import annotations

import json
import math
import re
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.companion import OnboardCore, OnboardOptions, Timeline
from bridge.dialect import load as load_dialect
from bridge.flightlog import FORMATS, LogError, detect_format, open_flight_log
from bridge.framing import encode
from bridge.tlog import TlogError, TlogWriter
from crp_onboard.frames import from_euler
from crp_onboard.gyro_attitude import HORIZON_S, GyroAttitude
from crp_onboard.params import PipelineParams, load_params

DEFAULT_MIN_RATE_HZ = 150.0  # below this, (5.2)'s timing (made for 200 Hz) does not hold
GAP_FACTOR = 2.5  # an interval longer than this many median intervals is a gap (lost samples)
ATTITUDE_KINDS = ("ATTITUDE_QUATERNION", "ATTITUDE")
AUTOPILOT_NAMES = {"MAV_AUTOPILOT_PX4": "PX4", "MAV_AUTOPILOT_ARDUPILOTMEGA": "ArduPilot"}
# The attitude is reconstructed at the IMU's rate when it is logged slower than this fraction of
# the IMU's rate (PX4 logs it at ~20 Hz, ArduPilot at ~10 Hz; crp's own tlogs carry both at 200)
RECONSTRUCT_BELOW = 0.75
LANDED_NAMES = {0: "landed state unknown", 1: "on the ground", 2: "in the air", 3: "taking off",
                4: "landing"}  # fmt: skip


@dataclass
class StreamFigures:
    """One stream's time stamps, summarized (rates from the median interval, which ignores
    the pauses of a log, e.g. ArduPilot's while disarmed)."""

    count: int = 0
    rate_hz: float = math.nan
    max_gap_ms: float = math.nan
    gaps: int = 0  # intervals longer than GAP_FACTOR median intervals

    @classmethod
    def of(cls, times_us: list[int]) -> StreamFigures:
        t = np.unique(np.asarray(times_us, dtype=np.int64))
        f = cls(count=len(times_us))
        if len(t) >= 2:
            dt = np.diff(t)
            median = float(np.median(dt))
            f.rate_hz = 1e6 / median
            f.max_gap_ms = float(dt.max()) / 1000
            f.gaps = int(np.count_nonzero(dt > GAP_FACTOR * median))
        return f

    def text(self) -> str:
        if self.count == 0:
            return "none"
        if self.count == 1:
            return "1 message"
        return (f"{self.count} at {self.rate_hz:.1f} Hz (median), largest gap "
                f"{self.max_gap_ms:.0f} ms, {self.gaps} gaps (> {GAP_FACTOR:g}x)")  # fmt: skip


@dataclass
class Detection:
    """One detection and the pipeline's events until the next one, times from this one."""

    t_usec: int
    events: list[tuple[int, str]] = field(default_factory=list)  # (µs after t_usec, text)
    phase: str = ""  # the flight phase the log says at t_D: armed or not, landed state, mode


@dataclass
class Reconstruction:
    """The attitude the pipeline was given: as logged, or the logged estimate carried with the
    gyro to each IMU stamp (:mod:`crp_onboard.gyro_attitude`)."""

    mode: str = "as logged"  # "reconstructed", "as logged"
    why: str = ""
    anchors: int = 0  # logged estimates it started from
    made: int = 0  # IMU stamps given a reconstructed attitude
    beyond_horizon: int = 0  # IMU samples more than HORIZON_S after the last estimate

    def text(self) -> str:
        if self.mode != "reconstructed":
            return f"attitude used: as logged ({self.why})"
        return (f"attitude used: RECONSTRUCTED at the IMU's rate ({self.why}): the logged "
                f"estimate carried with the gyro to {self.made} IMU stamps from {self.anchors} "
                f"logged ones; {self.beyond_horizon} IMU samples more than {HORIZON_S:g} s after "
                "an estimate were left without (error against the logged attitude: "
                "docs/logs.md; --no-reconstruct to pair with the attitude as logged)")  # fmt: skip


@dataclass
class ReplaySummary:
    """What a replay read, used and dropped, and what it detected (see the module docstring)."""

    path: str
    format: str
    min_rate_hz: float
    start_usec: int | None = None
    end_usec: int | None = None
    autopilot: str | None = None  # "PX4", "ArduPilot", another MAV_AUTOPILOT name, None
    autopilot_ids: tuple[int, int] | None = None
    mav_type: int | None = None
    imu: StreamFigures = field(default_factory=StreamFigures)
    attitude: StreamFigures = field(default_factory=StreamFigures)
    attitude_kind: str | None = None
    reconstruction: Reconstruction = field(default_factory=Reconstruction)
    clock_offset_usec: int | None = None  # record time − autopilot time, at the first stamp
    samples_used: int = 0
    dropped: Counter = field(default_factory=Counter)  # IMU samples, by reason
    not_armed: Counter = field(default_factory=Counter)  # used, detection off, by reason
    other_counts: Counter = field(default_factory=Counter)  # the core's other counters
    before: list[tuple[int, str]] = field(default_factory=list)  # events before detection 1
    detections: list[Detection] = field(default_factory=list)
    sent: Counter = field(default_factory=Counter)  # messages the core sent, by type
    commands: Counter = field(default_factory=Counter)  # COMMAND_LONG/INT sent, by command
    setpoints: Counter = field(default_factory=Counter)  # SET_*_TARGET sent, by type
    notes: list[str] = field(default_factory=list)  # damage the reader skipped and read past
    damage: str | None = None

    @property
    def evaluated(self) -> int:
        """Samples the detector evaluated: used while detection was armed (in the air)."""
        return self.samples_used - sum(self.not_armed.values())

    @property
    def duration_s(self) -> float:
        if self.start_usec is None:
            return 0.0
        return (self.end_usec - self.start_usec) / 1e6

    @property
    def imu_too_slow(self) -> bool:
        return self.imu.count == 0 or not self.imu.rate_hz >= self.min_rate_hz

    @property
    def attitude_too_slow(self) -> bool:
        """The attitude the pipeline got is slower than detection needs (a reconstructed one
        comes at the IMU's rate)."""
        if self.reconstruction.mode == "reconstructed":
            return self.imu_too_slow
        return self.attitude.count == 0 or not self.attitude.rate_hz >= self.min_rate_hz

    def text(self) -> str:
        lines = [f"{self.path} ({FORMATS.get(self.format, self.format)}, "
                 f"{self.duration_s:.1f} s)"]  # fmt: skip
        if self.autopilot is None:
            lines.append("  autopilot: none seen (no autopilot HEARTBEAT in the log)")
        else:
            s, c = self.autopilot_ids
            lines.append(f"  autopilot: {self.autopilot} (system {s}, component {c})")
        lines.append(f"  HIGHRES_IMU: {self.imu.text()}")
        lines.append(f"  attitude ({self.attitude_kind or 'ATTITUDE_QUATERNION or ATTITUDE'}): "
                     f"{self.attitude.text()}")  # fmt: skip
        if self.attitude.count:
            lines.append("  " + self.reconstruction.text())
        if self.imu.count == 0:
            lines.append(f"  NO HIGHRES_IMU: nothing to detect with (detection needs it at "
                         f"{self.min_rate_hz:g} Hz or more)")  # fmt: skip
        elif self.imu_too_slow:
            lines.append(f"  IMU TOO SLOW: {self.imu.rate_hz:.1f} Hz is below the "
                         f"{self.min_rate_hz:g} Hz detection needs ((5.2) is timed for 200 Hz "
                         "samples): detections on this log are not valid")  # fmt: skip
        if self.imu.count and self.attitude.count == 0:
            lines.append("  NO ATTITUDE: no IMU sample can be paired with an attitude")
        elif (
            self.imu.count
            and self.attitude_too_slow
            and self.reconstruction.mode != ("reconstructed")
        ):  # (a reconstructed attitude comes at the IMU's rate: the IMU line says it)
            lines.append(f"  ATTITUDE TOO SLOW: {self.attitude.rate_hz:.1f} Hz is below the "
                         f"{self.min_rate_hz:g} Hz detection needs (each sample is rotated by "
                         "(5.1) with the attitude of its time)")  # fmt: skip
        dropped = sum(self.dropped.values())
        lines.append(f"  samples used: {self.samples_used}; dropped: {dropped}"
                     + _reasons(self.dropped))  # fmt: skip
        not_armed = sum(self.not_armed.values())
        if not_armed:
            lines.append(f"  used with detection off: {not_armed}" + _reasons(self.not_armed))
        lines.append(f"  evaluated by the detector (detection armed: armed, in the air): "
                     f"{self.evaluated}")  # fmt: skip
        for what, sent in (("commands", self.commands), ("setpoints", self.setpoints)):
            if sent:
                lines.append(f"  {what} sent: " + ", ".join(f"{k} {v}" for k, v in
                                                              sent.most_common()))  # fmt: skip
        for note in self.notes:
            lines.append(f"  SKIPPED damage: {note}")
        if self.other_counts:
            lines.append("  also: " + ", ".join(f"{k} {v}" for k, v in self.other_counts.items()))
        for t, text, n, t_last in _collapse(self.before):
            again = f"  (x{n}, the last at {self._log_time(t_last).strip()})" if n > 1 else ""
            lines.append(f"  {self._log_time(t)}  {text}{again}")
        if not self.detections:
            lines.append("  no collision detected")
        for i, d in enumerate(self.detections, 1):
            lines.append(f"  detection {i} at {self._log_time(d.t_usec)} (t_D), {d.phase}:")
            for dt, text, n, dt_last in _collapse(d.events):
                again = f"  (x{n}, the last at t_D {dt_last / 1000:+.1f} ms)" if n > 1 else ""
                lines.append(f"    t_D {dt / 1000:+8.1f} ms  {text}{again}")
        if self.damage:
            lines.append(f"  STOPPED at damage: {self.damage}")
        return "\n".join(lines)

    def log_seconds(self, t: int) -> float | None:
        """Seconds from the log's first record of a time ``t`` on the autopilot's clock (the
        clock of every sample and event), None before the log's first time stamp. A tlog's
        records are stamped by the recorder's wall clock, a ULog's or DataFlash log's by the
        autopilot's; :attr:`clock_offset_usec` maps one onto the other."""
        if self.start_usec is None or self.clock_offset_usec is None:
            return None
        s = (t + self.clock_offset_usec - self.start_usec) / 1e6
        return s if s >= 0 else None

    def _log_time(self, t: int) -> str:
        s = self.log_seconds(t)
        if s is None:
            return "   start  "  # said before the log's first time stamp (e.g. at its HEARTBEAT)
        return f"{s:8.3f} s"

    def to_json(self) -> dict:
        """The summary as plain data (``crp replay --json``): times in s from the log's start."""

        def figures(f: StreamFigures) -> dict:
            return {"count": f.count, "rate_hz": _finite(f.rate_hz),
                    "max_gap_ms": _finite(f.max_gap_ms), "gaps": f.gaps}  # fmt: skip

        r = self.reconstruction
        return {
            "log": self.path,
            "format": self.format,
            "duration_s": self.duration_s,
            "autopilot": self.autopilot,
            "autopilot_ids": list(self.autopilot_ids) if self.autopilot_ids else None,
            "min_rate_hz": self.min_rate_hz,
            "rates": {
                "imu": figures(self.imu),
                "attitude_logged": figures(self.attitude),
                "attitude_kind": self.attitude_kind,
            },
            "attitude_used": {
                "mode": r.mode,
                "why": r.why,
                "anchors": r.anchors,
                "reconstructed": r.made,
                "beyond_horizon": r.beyond_horizon,
                "horizon_s": HORIZON_S,
            },
            "samples_used": self.samples_used,
            "dropped": dict(self.dropped),
            "used_with_detection_off": dict(self.not_armed),
            "evaluated_in_air": self.evaluated,
            "detections": [
                {
                    "t_s": self.log_seconds(d.t_usec),
                    "t_usec": d.t_usec,
                    "phase": d.phase,
                    "events": [{"dt_ms": dt / 1000, "text": text} for dt, text in d.events],
                }
                for d in self.detections
            ],
            "commands_sent": dict(self.commands),
            "setpoints_sent": dict(self.setpoints),
            "messages_sent": dict(self.sent),
            "skipped_damage": list(self.notes),
            "damage": self.damage,
        }


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _collapse(events: list[tuple[int, str]]) -> list[tuple[int, str, int, int]]:
    """Runs of events that differ only in their figures (the core says "IMU 52 Hz", then
    "IMU 54 Hz", ...) as (first time, first text, how many, last time)."""
    out: list[list] = []
    for t, text in events:
        if out and _reason_kind(out[-1][1]) == _reason_kind(text):
            out[-1][2] += 1
            out[-1][3] = t
        else:
            out.append([t, text, 1, t])
    return [tuple(e) for e in out]


def _reasons(c: Counter) -> str:
    if not c:
        return ""
    return " (" + ", ".join(f"{k}: {v}" for k, v in c.most_common()) + ")"


@dataclass
class ReplayResult:
    timeline: Timeline
    summary: ReplaySummary


class AttitudeFeed:
    """Between the log and the core: the autopilot's logged attitude in, an attitude at each of
    its IMU stamps out (:mod:`crp_onboard.gyro_attitude`), so that every IMU sample meets a q̂
    of its own time. The logged estimates are only its anchors: the core sees the
    reconstruction, stamped as the IMU sample (time_boot_ms = time_usec // 1000, rates = the
    gyro), as an autopilot streaming both at the IMU's rate would send it."""

    def __init__(self, dialect, figures: Reconstruction):
        self.dialect = dialect
        self.attitude = GyroAttitude()
        self.quaternion_seen = False
        self.figures = figures
        self._mavs: dict[tuple[int, int], object] = {}

    def feed(self, msg, src: tuple[int, int]) -> list:
        kind = msg.get_type()
        if kind == "ATTITUDE_QUATERNION":
            self.quaternion_seen = True
            self.attitude.anchor(int(msg.time_boot_ms) * 1000, (msg.q1, msg.q2, msg.q3, msg.q4))
            self.figures.anchors += 1
            return []
        if kind == "ATTITUDE":
            if not self.quaternion_seen:  # (as the intake: Euler angles only without a q)
                q = from_euler(msg.roll, msg.pitch, msg.yaw)
                self.attitude.anchor(int(msg.time_boot_ms) * 1000, q)
                self.figures.anchors += 1
            return []
        if kind != "HIGHRES_IMU":
            return [msg]
        gyro = (msg.xgyro, msg.ygyro, msg.zgyro)
        if not all(map(math.isfinite, gyro)):
            return [msg]  # the intake drops it, and counts it
        q = self.attitude.imu(int(msg.time_usec), gyro)
        if q is None:
            if self.attitude.q is not None:
                self.figures.beyond_horizon += 1
            return [msg]
        mav = self._mavs.get(src)
        if mav is None:
            mav = self._mavs[src] = self.dialect.MAVLink(None, srcSystem=src[0],
                                                         srcComponent=src[1])  # fmt: skip
        att = self.dialect.MAVLink_attitude_quaternion_message(
            (int(msg.time_usec) // 1000) & 0xFFFFFFFF, q[0], q[1], q[2], q[3], gyro[0], gyro[1],
            gyro[2], [0.0] * 4)  # fmt: skip
        att.pack(mav)
        self.figures.made += 1
        return [msg, att]


def _read_all(log) -> tuple[list, Exception | None]:
    """Every (time, message) of a log, and the damage that stopped it (or None)."""
    records: list = []
    try:
        for record in log:
            records.append(record)
    except (LogError, TlogError) as exc:
        return records, exc
    return records, None


def _plan(records: list, own: tuple[int, int], enabled: bool) -> Reconstruction:
    """Whether to reconstruct: the autopilot's attitude logged slower than RECONSTRUCT_BELOW of
    its IMU's rate (from the median intervals of the whole log)."""
    imu: list[int] = []
    att: dict[str, list[int]] = {k: [] for k in ATTITUDE_KINDS}
    for _, m in records:
        if (m.get_srcSystem(), m.get_srcComponent()) == own:
            continue
        kind = m.get_type()
        if kind == "HIGHRES_IMU":
            imu.append(int(m.time_usec))
        elif kind in att:
            att[kind].append(int(m.time_boot_ms) * 1000)
    stamps = next((att[k] for k in ATTITUDE_KINDS if att[k]), [])
    r_imu, r_att = StreamFigures.of(imu).rate_hz, StreamFigures.of(stamps).rate_hz
    if not enabled:
        return Reconstruction("as logged", "--no-reconstruct")
    if not (math.isfinite(r_imu) and math.isfinite(r_att)):
        return Reconstruction("as logged", "no IMU and attitude to reconstruct from")
    if r_att >= RECONSTRUCT_BELOW * r_imu:
        return Reconstruction("as logged", f"logged at {r_att:.0f} Hz, the IMU's rate")
    return Reconstruction("reconstructed", f"logged at {r_att:.1f} Hz, the IMU at {r_imu:.1f} Hz")


def replay_log(path_in: str | Path, path_out: str | Path | None, params: PipelineParams,
               options: OnboardOptions | None = None, realtime: bool = False,
               min_rate_hz: float | None = None,
               reconstruct: bool = True) -> ReplayResult:  # fmt: skip
    """Replay any flight log through a fresh onboard core (outputs to ``path_out`` if given).

    With ``reconstruct`` (the default) a log whose attitude is slower than its IMU gives the
    pipeline the logged attitude carried with the gyro to every IMU stamp (:class:`AttitudeFeed`;
    the summary says so). A damaged log raises its LogError (or TlogError) after everything
    before the damage was processed and written, with the summary attached as the exception's
    ``summary``.
    """
    options = options or OnboardOptions(quiet=True)
    dialect = load_dialect()
    vehicle_params = getattr(params, "vehicle", None)
    if min_rate_hz is None:
        min_rate_hz = float(getattr(vehicle_params, "min_rate", DEFAULT_MIN_RATE_HZ))
    elif vehicle_params is not None and hasattr(vehicle_params, "min_rate"):
        vehicle_params.min_rate = float(min_rate_hz)
    kind = detect_format(path_in)
    summary = ReplaySummary(str(path_in), kind, float(min_rate_hz))
    own = (options.system_id, options.component_id)
    log = open_flight_log(path_in, dialect)
    records, error = _read_all(log)
    summary.notes = list(getattr(log, "notes", []))
    summary.reconstruction = _plan(records, own, reconstruct)
    feed = (AttitudeFeed(dialect, summary.reconstruction)
            if summary.reconstruction.mode == "reconstructed" else None)  # fmt: skip
    core = OnboardCore(params, options, dialect)
    writer = TlogWriter(path_out) if path_out else None
    imu_times: list[int] = []
    att_times: dict[str, list[int]] = {k: [] for k in ATTITUDE_KINDS}
    detections: list[tuple[int, str]] = []
    not_armed: Counter = Counter()
    variants: dict[str, Counter] = {}
    start_wall = start_log = None
    try:
        for usec, msg in records:
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if src == own:
                continue  # the recording companion's own output
            if summary.start_usec is None:
                summary.start_usec = usec
            summary.end_usec = usec
            if realtime:
                if start_wall is None:
                    start_wall, start_log = time.monotonic(), usec
                delay = (usec - start_log) * 1e-6 - (time.monotonic() - start_wall)
                if delay > 0:
                    time.sleep(delay)
            kind = msg.get_type()
            # (the autopilot's ids: None until the core has chosen one, with some cores)
            target = core.target
            from_autopilot = target is not None and src == tuple(target)
            if from_autopilot:
                stamp = None
                if kind == "HIGHRES_IMU":
                    imu_times.append(stamp := int(msg.time_usec))
                elif kind in att_times:
                    att_times[kind].append(stamp := int(msg.time_boot_ms) * 1000)
                if stamp is not None and summary.clock_offset_usec is None:
                    summary.clock_offset_usec = usec - stamp
            inputs = feed.feed(msg, src) if feed is not None and from_autopilot else [msg]
            for m in inputs:
                used_before = _samples_used(core)
                replies = core.handle(m)
                if kind == "HEARTBEAT" and summary.autopilot is None and core.autopilot_seen:
                    summary.autopilot = _autopilot_name(dialect, msg.autopilot)
                    summary.autopilot_ids = tuple(core.target)
                    summary.mav_type = int(msg.type)
                used = _samples_used(core) - used_before
                off = getattr(core, "detection_off", None)
                if used and off:
                    not_armed[_reason_kind(off)] += used
                    variants.setdefault(_reason_kind(off), Counter())[off] += used
                if core.timeline.detect_usec is not None and (
                    not detections or core.timeline.detect_usec != detections[-1][0]
                ):
                    detections.append((core.timeline.detect_usec, _phase(core)))
                for reply in replies:
                    _count_sent(summary, dialect, reply)
                if writer:  # (packing is most of a reply's cost: only when it is written)
                    for reply in replies:
                        writer.write(usec, encode(reply, core.mav))
    finally:
        if writer:
            writer.close()
    if summary.clock_offset_usec is None and summary.format != "tlog":
        summary.clock_offset_usec = 0  # a ULog or DataFlash log is stamped by the autopilot
    _finish(summary, core, imu_times, att_times, detections, _label_kinds(not_armed, variants))
    if error is not None:
        summary.damage = str(error)
        error.summary = summary
        raise error
    return ReplayResult(core.timeline, summary)


def _phase(core: OnboardCore) -> str:
    """The flight phase the log's autopilot reports now: armed, landed state, mode."""
    v = core.vehicle
    armed = {True: "armed", False: "disarmed", None: "arming unknown"}[getattr(v, "armed", None)]
    landed = LANDED_NAMES.get(getattr(v, "landed_state", 0), "landed state unknown")
    mode = v.mode if getattr(v, "custom_mode", None) is not None else None
    return f"{armed}, {landed}" + (f", {mode}" if mode else "")


def _count_sent(summary: ReplaySummary, dialect, reply) -> None:
    kind = reply.get_type()
    summary.sent[kind] += 1
    if kind in ("COMMAND_LONG", "COMMAND_INT"):
        enum = dialect.enums["MAV_CMD"].get(int(reply.command))
        summary.commands[enum.name if enum is not None else f"MAV_CMD {reply.command}"] += 1
    elif kind.startswith("SET_") and kind.endswith("_TARGET"):
        summary.setpoints[kind] += 1


def replay(path_in: str | Path, path_out: str | Path | None, params: PipelineParams,
           options: OnboardOptions | None = None, realtime: bool = False) -> Timeline:  # fmt: skip
    """:func:`replay_log`'s timeline only (the onboard tests' interface)."""
    return replay_log(path_in, path_out, params, options, realtime).timeline


def _samples_used(core: OnboardCore) -> int:
    stream = getattr(core, "stream", None)
    return stream.samples_used if stream is not None else core.timeline.samples


def _reason_kind(reason: str) -> str:
    """A detection-off reason without its figures, so that counts add up by kind."""
    return re.sub(r"\d+(\.\d+)?", "#", reason)


def _label_kinds(counts: Counter, variants: dict[str, Counter]) -> Counter:
    """Counts by kind, each labelled with its most frequent wording (e.g. "IMU 25 Hz, ...")."""
    return Counter({variants[k].most_common(1)[0][0]: n for k, n in counts.items()})


def _autopilot_name(dialect, autopilot: int) -> str:
    for name, short in AUTOPILOT_NAMES.items():
        if getattr(dialect, name) == autopilot:
            return short
    enum = dialect.enums["MAV_AUTOPILOT"].get(autopilot)
    return enum.name if enum is not None else f"MAV_AUTOPILOT {autopilot}"


def _finish(summary: ReplaySummary, core: OnboardCore, imu_times, att_times, detections,
            not_armed) -> None:  # fmt: skip
    summary.imu = StreamFigures.of(imu_times)
    summary.attitude_kind = next((k for k in ATTITUDE_KINDS if att_times[k]), None)
    if summary.attitude_kind:
        summary.attitude = StreamFigures.of(att_times[summary.attitude_kind])
    summary.samples_used = _samples_used(core)
    stream = getattr(core, "stream", None)
    if stream is not None:
        summary.dropped.update(stream.dropped)
    elif core.intake.pairer.unpaired:
        summary.dropped["before first attitude"] += core.intake.pairer.unpaired
    summary.not_armed = not_armed
    summary.other_counts.update(core.timeline.counts)
    events = sorted(core.timeline.events, key=lambda e: e[0])
    summary.detections = [Detection(t, phase=phase) for t, phase in detections]
    for t, text in events:
        owner = None
        for d in summary.detections:
            if d.t_usec <= t:
                owner = d
        if owner is None:
            summary.before.append((t, text))
        else:
            owner.events.append((t - owner.t_usec, text))


def run(args) -> int:
    params = load_params(args.params)
    if args.no_characterization:
        params.characterization.enabled = False
    path = Path(args.log)
    if not path.is_file():
        raise ValueError(f"{path}: no such log")
    if args.min_rate is not None and not args.min_rate > 0:
        raise ValueError(f"--min-rate {args.min_rate:g}: must be a rate above 0 Hz")
    out = args.out or str(path.with_suffix("")) + "-replay.tlog"
    json_path = getattr(args, "json", None)
    reconstruct = not getattr(args, "no_reconstruct", False)
    t0 = time.perf_counter()
    try:
        result = replay_log(path, out, params, OnboardOptions(quiet=True), args.realtime,
                            args.min_rate, reconstruct)  # fmt: skip
    except (LogError, TlogError) as exc:
        summary = getattr(exc, "summary", None)
        if summary is None:  # nothing read: not a log at all
            raise
        print(f"crp replay: {summary.samples_used} samples in {time.perf_counter() - t0:.2f} s "
              f"-> {out}")  # fmt: skip
        print(summary.text())
        _write_json(json_path, summary)
        print(f"crp replay: error: {exc}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    print(f"crp replay: {result.summary.samples_used} samples in {wall:.2f} s -> {out}")
    print(result.summary.text())
    _write_json(json_path, result.summary)
    return 0


def _write_json(path: str | None, summary: ReplaySummary) -> None:
    if path:
        Path(path).write_text(json.dumps(summary.to_json(), indent=1) + "\n")
        print(f"crp replay: summary -> {path}")
