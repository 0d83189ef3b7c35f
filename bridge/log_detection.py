"""The collision detector judged on a real flight log: false detections in the air, at touchdowns.

No log of the real corpus (../shared/reallogs) holds a wall collision, so every detection on
one is false. :func:`judge_log` reads a log (:func:`bridge.flightlog.open_flight_log`), gives
each IMU sample the attitude at its stamp (the logged estimate carried with the gyro,
:mod:`crp_onboard.gyro_attitude`, as ``crp replay`` does) and feeds the flight code's
:class:`~crp_onboard.identification.CollisionIdentification` node with only the gates that
come from the log itself, as the companion applies them:

* **in the air**: HEARTBEAT armed and EXTENDED_SYS_STATE IN_AIR, for at least
  ``vehicle.arm_delay`` (1 s) since both last held (the companion's gate,
  :meth:`crp_onboard.vehicle_state.VehicleState.gate`);
* **at a touchdown**: armed, from ``TOUCHDOWN_BEFORE_S`` before to ``TOUCHDOWN_AFTER_S`` after
  a landing event (the landed state turning ON_GROUND, a disarm from the air, or the log ending
  armed in the air, as a crash that cuts the power ends it), *whatever the landed state says*:
  ArduCopter still reports IN_AIR through a hard landing, PX4 LANDING, and a drop or a crash
  is not announced at all, so the detector must not fire there by itself.

Every other sample is only observed (:meth:`CollisionIdentification.observe`: the estimates
learn, the flag cannot rise), as while the gate holds detection off. Each detection is counted
(the flag is cleared after it) and classed by where it fell. The rate gate is not applied: at
the design rate it is met by the reconstruction; a log below it (ArduPilot's 25-56 Hz IMU) is
judged at its own rate and said so (``design_rate``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from crp_onboard import topics
from crp_onboard.bus import Bus
from crp_onboard.frames import G
from crp_onboard.gyro_attitude import GyroAttitude
from crp_onboard.identification import CollisionIdentification
from crp_onboard.messages import Sample
from crp_onboard.params import PipelineParams, load_params

TOUCHDOWN_BEFORE_S = 6.0  # s before a landing event (as MANIFEST.md's touchdown peaks)
TOUCHDOWN_AFTER_S = 1.0  # s after it
DESIGN_RATE_HZ = 150.0  # the companion's min_rate: below it the log is judged at its own rate
_ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED
_IN_AIR, _ON_GROUND = 2, 1  # MAV_LANDED_STATE_*
_NOT_AN_AUTOPILOT = 8  # MAV_AUTOPILOT_INVALID (a ground station's HEARTBEAT)


@dataclass
class LogJudgement:
    """What the detector did on one log (times in s from the log's first message)."""

    log: str
    imu_hz: float = math.nan
    attitude_hz: float = math.nan
    imu_samples: int = 0
    air_samples: int = 0  # evaluated in the air
    touchdown_samples: int = 0  # evaluated at touchdowns (not also in the air)
    touchdowns: list[float] = field(default_factory=list)  # landing events
    air_detections: list[float] = field(default_factory=list)
    touchdown_detections: list[float] = field(default_factory=list)
    held_air_samples: int = 0  # in the air, with detection held off after a ground impact
    max_air_change_g: float = 0.0  # the largest horizontal change ‖d_h‖ in the air (robust), g
    after_impact_s: list[float] = field(default_factory=list)  # t_D − the last impact (< 1 s)
    note: str = ""  # damage read up to, or why it was not judged

    @property
    def design_rate(self) -> bool:
        return self.imu_hz >= DESIGN_RATE_HZ


def _gated_samples(path: Path, params: PipelineParams):
    """One log's samples as (Sample, armed, in the air by the gate), its landing events (µs),
    the IMU and attitude stamps, its first time stamp and what damage stopped it."""
    from bridge.flightlog import LogError, open_flight_log
    from bridge.tlog import TlogError

    attitude = GyroAttitude()
    armed, landed = False, 0
    ready_since: int | None = None
    delay_us = round(params.vehicle.arm_delay * 1e6)
    quaternion_seen = False
    samples: list[tuple[Sample, bool, bool]] = []
    events: list[int] = []  # landing events, µs
    airborne_since: int | None = None  # armed and not on the ground since (µs, a sample's)
    imu_t: list[int] = []
    att_t: list[int] = []
    t_first: int | None = None
    note = ""

    def touched_down() -> None:
        """A landing event now, if airborne long enough before (the landed state of ArduCopter
        flickers between on the ground and in the air at 50 Hz while it sits on the ground)."""
        nonlocal airborne_since
        if airborne_since is not None and samples:
            t = samples[-1][0].time_usec
            if t - airborne_since >= delay_us:
                events.append(t)
        airborne_since = None

    try:
        for usec, m in open_flight_log(path):
            t_first = usec if t_first is None else t_first
            kind = m.get_type()
            if kind == "HEARTBEAT" and m.autopilot != _NOT_AN_AUTOPILOT:
                armed = bool(m.base_mode & _ARMED)
                if not armed:
                    touched_down()
            elif kind == "EXTENDED_SYS_STATE":
                landed = m.landed_state
                if landed == _ON_GROUND:
                    touched_down()
            elif kind == "ATTITUDE_QUATERNION":
                quaternion_seen = True
                att_t.append(m.time_boot_ms * 1000)
                attitude.anchor(m.time_boot_ms * 1000, (m.q1, m.q2, m.q3, m.q4))
            elif kind == "ATTITUDE" and not quaternion_seen:
                from crp_onboard.frames import from_euler

                att_t.append(m.time_boot_ms * 1000)
                attitude.anchor(m.time_boot_ms * 1000, from_euler(m.roll, m.pitch, m.yaw))
            elif kind == "HIGHRES_IMU":
                gyro = (m.xgyro, m.ygyro, m.zgyro)
                imu_t.append(m.time_usec)
                q = attitude.imu(m.time_usec, gyro)
                if q is None:
                    continue
                t = int(m.time_usec)
                if armed and landed == _IN_AIR:
                    ready_since = t if ready_since is None else ready_since
                else:
                    ready_since = None
                in_air = ready_since is not None and t - ready_since >= delay_us
                if armed and landed not in (0, _ON_GROUND) and airborne_since is None:
                    airborne_since = t
                s = Sample(t, np.array((m.xacc, m.yacc, m.zacc)), np.array(gyro), np.array(q))
                samples.append((s, armed, in_air))
    except (LogError, TlogError) as exc:
        note = f"read up to the damage: {str(exc).split(': ', 1)[-1]}"
    if armed:  # the log ends armed in the air: a crash that cut the power ends it so
        touched_down()
    return samples, events, imu_t, att_t, t_first, note


def judge_log(path: str | Path, params: PipelineParams | None = None,
              detector: str | None = None) -> LogJudgement:  # fmt: skip
    """The detector (``params.identification``, or its ``detector`` setting replaced) over one
    log with the log's own gates (module docstring)."""
    path = Path(path)
    params = params or load_params()
    ident = params.identification
    if detector is not None:
        ident = replace(ident, detector=detector)
    samples, events, imu_t, att_t, t0, note = _gated_samples(path, params)
    j = LogJudgement(path.name, note=note, imu_samples=len(imu_t))
    if len(imu_t) > 1:
        j.imu_hz = 1e6 / float(np.median(np.diff(np.unique(imu_t))))
    if len(att_t) > 1:
        j.attitude_hz = 1e6 / float(np.median(np.diff(np.unique(att_t))))
    if not samples:
        j.note = j.note or ("no HIGHRES_IMU" if not imu_t else "no attitude")
        return j
    windows = [(t - TOUCHDOWN_BEFORE_S * 1e6, t + TOUCHDOWN_AFTER_S * 1e6) for t in events]
    j.touchdowns = [(t - t0) / 1e6 for t in events]
    bus = Bus()
    node = CollisionIdentification(bus, ident)
    hits: list = []
    bus.subscribe(topics.COLLISION_DETECTED, hits.append)
    impact_before = None  # the detector's last ground impact as of the previous sample
    for s, armed, in_air in samples:
        t = s.time_usec
        at_touchdown = armed and any(a <= t <= b for a, b in windows)
        if not (in_air or at_touchdown):
            node.observe(s)
            impact_before = getattr(node.detector, "impact_usec", None)
            continue
        if at_touchdown:
            j.touchdown_samples += 1
        else:
            j.air_samples += 1
        bus.publish(topics.SAMPLE, s)
        bus.spin()
        held = getattr(node.detector, "hold_until", -(2**62))
        change = getattr(node.detector, "change", None)
        if change is not None and not at_touchdown:
            h = math.hypot(change[0], change[1]) / G
            j.max_air_change_g = max(j.max_air_change_g, h)
        impact_now = getattr(node.detector, "impact_usec", None)
        if not at_touchdown and t <= held:
            j.held_air_samples += 1
        if hits:  # t_D (the robust detector hands ê_N over one sample later)
            t_d = hits[0].time_usec
            where = any(a <= t_d <= b for a, b in windows)
            (j.touchdown_detections if where else j.air_detections).append((t_d - t0) / 1e6)
            if impact_before is not None and 0 <= t_d - impact_before < 1_000_000:
                j.after_impact_s.append((t_d - impact_before) / 1e6)
            hits.clear()
            node.clear()  # count every spike, not only the first
        impact_before = impact_now
    return j
