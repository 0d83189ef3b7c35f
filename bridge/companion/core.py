"""``OnboardCore``: MAVLink in, MAVLink out, the pipeline in between, with no clock and no I/O.

A live flight and a replay of its tlog give the same frames: everything time-driven (the
companion's HEARTBEAT at 1 Hz, the start-up requests, retries) runs on the autopilot's time
stamps, not on the wall clock (and, while no IMU sample arrives, on the autopilot's 1 Hz
HEARTBEAT). The protocols are handled apart: the 200 Hz inputs
(:mod:`.intake`), the vehicle's state (``crp_onboard.vehicle_state``), the parameters read
(:mod:`.parameters`), the mode handshake (:mod:`.modes`) and what is published
(:mod:`.publisher`); this module routes messages to them and gates the pipeline.

It also watches its inputs: at every HEARTBEAT of the autopilot it checks that the IMU and the
attitude arrived since the last one, from the autopilot, fast enough; if not, it says so loudly
(console and STATUSTEXT: "cannot detect") and asks the autopilot again for the stream
(MAV_CMD_SET_MESSAGE_INTERVAL) at once, then after 1, 2, 4, 8 and every 16 s until it is back
(an autopilot that cannot send 200 Hz is not asked three times a second for a whole flight).
The same STATUSTEXT is said at most once per ``[vehicle] text_repeat`` s (10 s).
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from bridge.companion.intake import SampleIntake
from bridge.companion.modes import ModeHandshake
from bridge.companion.parameters import ParameterReader
from bridge.companion.publisher import Publisher, report_text
from bridge.dialect import load as load_dialect
from bridge.statustext import StatusTextSender
from crp_onboard.messages import RECOVERING, AttitudeSetpoint, PositionEstimate, Sample
from crp_onboard.params import PipelineParams
from crp_onboard.pipeline import Pipeline, StepOutput
from crp_onboard.stream_health import WRONG_SOURCE, StreamHealth
from crp_onboard.vehicle_state import Autopilot, Notice, VehicleState

SAMPLE_INTERVAL_US = 5000  # the 200 Hz the pipeline is designed for
INPUT_STREAMS = (
    (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, SAMPLE_INTERVAL_US),
    (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, SAMPLE_INTERVAL_US),
    (mavlink.MAVLINK_MSG_ID_ATTITUDE, SAMPLE_INTERVAL_US),
    (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200_000),  # the landed state, 5 Hz
    (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000),  # the hand-back's hold point, 50 Hz
)
_SAMPLES = frozenset({"HIGHRES_IMU", "ATTITUDE_QUATERNION", "ATTITUDE"})
# the same hold point again after (µs): PX4 (Offboard's stream, 50 Hz), ArduCopter (1 Hz)
POSITION_TARGET_INTERVAL_US = {True: 20_000, False: 1_000_000}
# the vehicle can no longer be commanded through a recovery
_GROUNDED = (mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_LANDING)
# detection switched off for these reasons is routine, said at INFO; any other at WARNING
_ROUTINE_OFF = ("disarmed", "on the ground", "in the air for", "settling", "flight mode")
_MSG_ID = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in _SAMPLES}
HEARTBEAT_US = 1_000_000  # the autopilot's HEARTBEAT period (MAVLink: 1 Hz)
WATCH_AFTER = 2  # HEARTBEATs after the start-up requests before a missing stream is said
MAX_REQUEST_WAIT_US = 16_000_000  # a stream still too slow is asked for again this often


@dataclass
class OnboardOptions:
    system_id: int = 1  # the vehicle's system id (a companion shares it)
    component_id: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
    named_value_float: bool = True
    request_streams: bool = True
    quiet: bool = False
    signing: object | None = None  # bridge.signing.Signing: sign all, accept only signed
    target_system: int | None = None  # the autopilot's system (None: system_id)
    target_component: int | None = None  # the autopilot's component (None: its HEARTBEAT's)


@dataclass
class Timeline:
    """What happened, for the console and for tests: (time_usec, text) events and counters."""

    events: list[tuple[int, str]] = field(default_factory=list)
    samples: int = 0
    first_recovery_setpoint_usec: int | None = None
    detect_usec: int | None = None
    cri: float = math.nan
    counts: Counter = field(default_factory=Counter)


class OnboardCore:
    """MAVLink in, MAVLink out, the pipeline in between (see the package docstring).

    For replay summaries and the console: :attr:`stream` (``StreamHealth``: rates, gaps,
    ``samples_used`` and ``dropped`` by reason), :attr:`vehicle` (``VehicleState``: autopilot,
    armed, landed state, mode), :attr:`detection_off` (why detection is not armed, or None)
    and :attr:`timeline`."""

    def __init__(self, params: PipelineParams, options: OnboardOptions | None = None,
                 dialect=None):  # fmt: skip
        self.opt = options or OnboardOptions()
        self.dialect = dialect or load_dialect()
        self.mav = self.dialect.MAVLink(
            None, srcSystem=self.opt.system_id, srcComponent=self.opt.component_id
        )
        if self.opt.signing is not None:
            from bridge.signing import apply

            apply(self.mav, self.opt.signing)
        self.params = params
        vp = params.vehicle
        self.vehicle = VehicleState(
            vp, self.opt.target_system or self.opt.system_id, self.opt.target_component
        )
        self.stream = StreamHealth(
            vp.min_rate,
            vp.rate_window,
            vp.rate_hysteresis,
            vp.detector_settle,
            params.identification.restart_after,
        )
        self.timeline = Timeline()
        # the message ids this core reads (a link may leave the others undecoded,
        # bridge.framing), filled from the dispatch table below; ATTITUDE leaves once
        # ATTITUDE_QUATERNION has been seen
        self.wanted_ids: set[int] = set()
        self.intake = SampleIntake(self.stream, vp.max_attitude_age, self.wanted_ids)
        self.parameters = ParameterReader(self.mav, self.vehicle)
        self.modes = ModeHandshake(self.mav, self.vehicle, self.timeline.counts)
        self.publisher = Publisher(self.mav, self.opt.named_value_float)
        self.texts = StatusTextSender(self.mav)  # long texts in MAVLink 2 chunks, whole
        self.detection_off: str | None = "no autopilot HEARTBEAT yet"
        self._position_sent: tuple | None = None  # (µs, hold point) last sent
        self.clock_usec = 0  # the autopilot's time: its newest IMU stamp, or + 1 s a HEARTBEAT
        self._said: dict[str, int] = {}  # STATUSTEXT → when last sent (clock_usec)
        self._watch = (0, 0, 0)  # IMU, attitude, wrong-source counts at the last HEARTBEAT
        self._heartbeats = 0  # the autopilot's, since it became known
        self._asked: dict[str, tuple[int, int]] = {}  # input → (next request at, wait) µs
        self._new_pipeline()
        self._dispatch = {
            "HEARTBEAT": self._heartbeat,
            "HIGHRES_IMU": self.intake_imu,
            "ATTITUDE_QUATERNION": self.intake_attitude_quaternion,
            "ATTITUDE": self.intake_attitude,
            "EXTENDED_SYS_STATE": lambda m: self.vehicle.extended_sys_state(m.landed_state),
            "SYS_STATUS": self._sys_status,
            "COMMAND_ACK": self.modes.ack,
            "PARAM_VALUE": self._param_value,
            "LOCAL_POSITION_NED": self._local_position,
        }
        self.wanted_ids.update(getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in self._dispatch)

    def _new_pipeline(self) -> None:
        self.pipeline = Pipeline(self.params)
        self.pipeline.detection_armed = False
        if self.parameters.hover_thrust is not None:
            self.pipeline.hover_thrust = self.parameters.hover_thrust
        self.intake.reset()

    @property
    def target(self) -> tuple[int, int]:
        """The autopilot: (system, component)."""
        return self.vehicle.target

    @property
    def autopilot_seen(self) -> bool:
        return self.vehicle.known

    @property
    def commanding(self) -> bool:
        """Whether this autopilot may be sent commands and setpoints at all."""
        ap = self.vehicle.autopilot
        return ap is Autopilot.PX4 or (
            ap is Autopilot.ARDUPILOT and self.parameters.guided_thrust is True
        )

    @property
    def recovering(self) -> bool:
        """True between a detection and the end of its recovery."""
        return self.pipeline.reorientation.phase in RECOVERING

    # ----- input --------------------------------------------------------------------------
    def handle(self, msg) -> list:
        """One received message → the messages to send now, in order."""
        kind = msg.get_type()
        handler = self._dispatch.get(kind)
        if handler is None:
            return []  # telemetry this process does not use (often left undecoded)
        if kind != "HEARTBEAT":
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if src != self.vehicle.target:
                if kind in _SAMPLES:
                    self.stream.dropped[WRONG_SOURCE] += 1
                else:
                    self.timeline.counts[f"{kind} from another system/component"] += 1
                return []
        return handler(msg) or []

    def intake_imu(self, msg) -> list:
        samples = self.intake.imu(msg)
        if samples is None:  # a repeat: the last status again
            last = self.publisher.last_status
            return [last] if last is not None else []
        return self._samples(samples)

    def intake_attitude_quaternion(self, msg) -> list:
        return self._samples(self.intake.attitude_quaternion(msg))

    def intake_attitude(self, msg) -> list:
        return self._samples(self.intake.attitude(msg))

    def _local_position(self, m) -> None:
        """The autopilot's position estimate, for the hand-back's hold point (PX4 and ArduPilot
        send LOCAL_POSITION_NED only while their estimate is valid)."""
        self.pipeline.position(PositionEstimate(
            int(m.time_boot_ms) * 1000, np.array([m.x, m.y, m.z], dtype=float),
            np.array([m.vx, m.vy, m.vz], dtype=float)))  # fmt: skip

    def _sys_status(self, m) -> None:
        self.vehicle.sys_status(m.onboard_control_sensors_present,
                                m.onboard_control_sensors_enabled,
                                m.onboard_control_sensors_health)  # fmt: skip

    def _samples(self, samples: list[Sample]) -> list:
        out: list = []
        for s in samples:
            out += self._process(s)
        return out

    def _heartbeat(self, msg) -> list:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        was_known = self.vehicle.known
        last = self.intake.last_imu_usec
        now = last if last >= 0 else None
        notices = self.vehicle.heartbeat(*src, msg.type, msg.autopilot, msg.base_mode,
                                         msg.custom_mode, now)  # fmt: skip
        out = self._say(notices, self.clock_usec)
        if not was_known and self.vehicle.known:
            out += self._startup_requests()
        elif self.vehicle.known and src == self.target:
            out += self._watch_streams()
        return out

    def _watch_streams(self) -> list:
        """At each HEARTBEAT of the autopilot: the inputs since the last one (module docstring)."""
        st = self.stream
        counts = (st.imu_received, st.attitude_received, st.dropped[WRONG_SOURCE])
        (imu0, att0, wrong0), self._watch = self._watch, counts
        if counts[0] == imu0:  # no new sample: the autopilot's clock advanced by a HEARTBEAT
            self.clock_usec += HEARTBEAT_US
        self._heartbeats += 1
        if self._heartbeats < WATCH_AFTER:
            return []  # the start-up requests may not have taken effect yet
        sysid, comp = self.target
        problems: list[str] = []
        again: list[str] = []
        if counts[0] == imu0:
            wrong = counts[2] - wrong0
            why = f", {wrong} input messages from another system/component" if wrong else ""
            problems.append(f"no IMU (HIGHRES_IMU) from {sysid}:{comp}{why}")
            again.append("HIGHRES_IMU")
        elif counts[1] == att0:
            problems.append(f"no attitude from {sysid}:{comp}")
            again += ["ATTITUDE_QUATERNION", "ATTITUDE"]
        missing = bool(problems)
        slow = [name for name in st.slow() if not (missing and name == "IMU")]
        for name in slow:
            hz = st.imu_rate_hz if name == "IMU" else st.attitude_rate_hz
            problems.append(f"{name} {hz:.0f} Hz")
            again += ["HIGHRES_IMU"] if name == "IMU" else ["ATTITUDE_QUATERNION", "ATTITUDE"]
        again = list(dict.fromkeys(again))
        for name in list(self._asked):
            if name not in again:  # back: its next fall is asked for at once
                del self._asked[name]
        if not problems:
            return []
        text = "CRP: cannot detect: " + ", ".join(problems)
        if slow:
            text += f" (below {st.min_rate_hz:g} Hz)"
        # one text per kind of problem, whatever its figures (a rate that wanders by 1 Hz)
        key = re.sub(r"\d+", "#", text)
        asked, out = self._request_again(again)
        if asked:
            text += f"; requesting {', '.join(asked)} at {1e6 / SAMPLE_INTERVAL_US:.0f} Hz again"
        notice = Notice(text, 2 if missing else 4, key=key)
        return self._say([notice], self.clock_usec) + out

    def _request_again(self, names: list[str]) -> tuple[list[str], list]:
        """MAV_CMD_SET_MESSAGE_INTERVAL (200 Hz) again for those of these inputs that are due:
        at once, then after 1, 2, 4, 8 and every 16 s while they stay slow (backing off).
        Returns (the names asked for, the commands); what is said about it is the caller's."""
        if not self.opt.request_streams or not self.commanding_known:
            return [], []
        sysid, comp = self.target
        asked, out = [], []
        for name in names:
            at, wait = self._asked.get(name, (self.clock_usec, HEARTBEAT_US // 2))
            if self.clock_usec < at:
                continue
            wait = min(2 * wait, MAX_REQUEST_WAIT_US)
            self._asked[name] = (self.clock_usec + wait, wait)
            self.timeline.counts[f"{name} interval requested again"] += 1
            asked.append(name)
            out.append(self.mav.command_long_encode(
                sysid, comp, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, _MSG_ID[name],
                SAMPLE_INTERVAL_US, 0, 0, 0, 0, 0))  # fmt: skip
        return asked, out

    @property
    def commanding_known(self) -> bool:
        """An autopilot crp knows how to address (PX4 or ArduPilot; not monitor-only)."""
        return self.vehicle.known and self.vehicle.autopilot is not Autopilot.UNKNOWN

    def warm_up(self, s: Sample, observe: bool) -> None:
        """A sample from before this core's first message, as a companion that has flown the
        approach has seen (``sitl.studies.flight``: a collision preset starts at the wall):
        its time stamps go to the stream health (rates, settling), and with ``observe`` the
        sample to the detector, which learns from it without flagging."""
        self.stream.imu(s.time_usec)
        self.stream.attitude(s.time_usec // 1000 * 1000)
        if observe:
            self.pipeline.identification.observe(s)

    def _param_value(self, msg) -> list:
        notices = self.parameters.value(msg)
        if self.parameters.hover_thrust is not None:
            self.pipeline.hover_thrust = self.parameters.hover_thrust
        return self._say(notices, max(self.intake.last_imu_usec, 0))

    def _startup_requests(self) -> list:
        if self.vehicle.autopilot is Autopilot.UNKNOWN:
            return []  # monitor only: nothing addressed to an autopilot crp does not know
        sysid, comp = self.target
        out = []
        if self.opt.request_streams:
            for msg_id, interval in INPUT_STREAMS:
                out.append(self.mav.command_long_encode(
                    sysid, comp, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval,
                    0, 0, 0, 0, 0))  # fmt: skip
        return out + self.parameters.requests()

    def _process(self, s: Sample) -> list:
        """One paired sample through the gate and the pipeline."""
        t = s.time_usec
        self.clock_usec = max(self.clock_usec, t)
        out: list = []
        reason = self.vehicle.gate(t) or self.stream.problem()
        if reason != self.detection_off:
            self.detection_off = reason
            if reason is None:
                out += self._say([Notice("CRP: detection armed")], t)
            else:
                severity = 6 if reason.startswith(_ROUTINE_OFF) else 4
                text, asked, again = f"CRP: detection off, {reason}", [], []
                if "Hz, below" in reason:  # a stream fell below its rate: ask for it again
                    imu = reason.startswith("IMU")
                    names = ["HIGHRES_IMU"] if imu else ["ATTITUDE_QUATERNION", "ATTITUDE"]
                    asked, again = self._request_again(names)
                if asked:
                    text += f"; requesting {', '.join(asked)} at 200 Hz again"
                out += self._say([Notice(text, severity)], t) + again
        self.pipeline.detection_armed = reason is None
        v = self.vehicle
        abort = None
        busy = self.recovering or self.pipeline.handback.active
        if busy and (v.armed is False or v.landed_state in _GROUNDED):
            abort = "CRP: aborted, vehicle " + ("disarmed" if v.armed is False else "landed")
        self.stream.samples_used += 1
        out += self.parameters.retry(t)
        return out + self._on_output(self.pipeline.step(s, abort), s.q)

    def _position_due(self, o: StepOutput, t: int) -> bool:
        """Whether this sample's position target goes out: PX4 the moving reference every
        ``POSITION_TARGET_INTERVAL_US`` (Offboard needs a stream); ArduCopter a new hold point
        at once and the same again every second (it flies a position target until the next,
        and starts a new leg on each)."""
        sp = o.position_setpoint
        px4 = self.vehicle.autopilot is Autopilot.PX4
        key = None if px4 else (*sp.hold.tolist(), sp.yaw)
        last = self._position_sent
        if last is not None and last[1] == key and t - last[0] < POSITION_TARGET_INTERVAL_US[px4]:
            return False
        self._position_sent = (t, key)
        return True

    def _say(self, notices: list[Notice], t: int) -> list:
        """Each notice to the console (the timeline) and in STATUSTEXT, the same text at most
        once per ``text_repeat`` s of the autopilot's clock."""
        out = []
        repeat = round(self.params.vehicle.text_repeat * 1e6)
        for n in notices:
            key = n.key or n.text
            last = self._said.get(key)
            if last is not None and 0 <= self.clock_usec - last < repeat:
                self.timeline.counts["STATUSTEXT repeats held back"] += 1
                continue
            if len(self._said) > 256:  # texts with figures in them: forget the old ones
                self._said = {k: v for k, v in self._said.items() if self.clock_usec - v < repeat}
            self._said[key] = self.clock_usec
            self.timeline.events.append((t, n.text))
            out.extend(self.texts.messages(n.severity, n.text))
        return out

    # ----- output -------------------------------------------------------------------------
    def _on_output(self, o: StepOutput, q_now=None) -> list:
        st = o.status
        t = st.time_usec
        tl = self.timeline
        tl.samples += 1
        out = self.publisher.heartbeat(t)
        if o.detected is not None:  # published with its ê_N, a sample after t_D (robust)
            tl.detect_usec = o.detected.time_usec
        if o.characterized is not None:
            tl.cri = o.characterized.cri
        for ph in o.phases:
            tl.events.append((ph.time_usec, ph.text))
            out.extend(self.texts.messages(ph.severity, ph.text))
        commanding = self.commanding
        px4 = self.vehicle.autopilot is Autopilot.PX4
        sp = o.setpoint
        if (
            o.modes
            and sp is None
            and q_now is not None
            and px4
            and any(m.mode == "offboard" for m in o.modes)
        ):
            # PX4 enters Offboard only with a live setpoint stream, and the benign stream may
            # not have started yet (the autopilot became known after the first samples): the
            # benign setpoint of this sample, the attitude it has at hover thrust, goes first
            sp = AttitudeSetpoint(t, q_now, None, self.pipeline.hover_thrust, recovery=False)
        # ArduCopter needs no setpoint stream before GUIDED_NOGPS: only from detection on
        if sp is not None and commanding and (px4 or sp.recovery or self.recovering):
            if sp.recovery and tl.first_recovery_setpoint_usec is None:
                tl.first_recovery_setpoint_usec = t
            out.append(self.publisher.setpoint(sp, t, self.target))
        if o.position_setpoint is not None and commanding and self._position_due(o, t):
            out.append(self.publisher.position_target(o.position_setpoint, t, self.target,
                                                      reference=px4))  # fmt: skip
        if o.report is not None:
            tl.events.append((t, report_text(o.report)))
            out.extend(self.texts.messages(5, report_text(o.report)))  # MAV_SEVERITY_NOTICE
            out.append(self.publisher.collision(o.report))
        # The mode request goes after the setpoint of the same sample: PX4 enters offboard only
        # with a live setpoint stream, and this one may be the first.
        for m in o.modes:
            if not commanding:
                tl.counts[f"mode {m.mode} not sent (monitor only)"] += 1
                continue
            out.append(self.modes.request(m.mode, t))
        if commanding:
            out += self.modes.retry(t)
        return out + self.publisher.status(st)
