"""``crp onboard``: the companion-computer process around the pipeline, over any MAVLink link.

:class:`OnboardCore` is the translation between MAVLink and the pure pipeline: it takes parsed
messages and returns the messages to send, with no clock and no I/O of its own, so that a live
flight and a replay of its tlog give the same frames. Everything time-driven (its HEARTBEAT at
1 Hz, the start-up requests) is driven by the autopilot's time stamps, not by the wall clock.

Whom it serves (``crp_onboard.vehicle_state``): the autopilot of ``--target-system`` (default:
the companion's own ``--system-id``), its component from its first HEARTBEAT (or
``--target-component``). Everything from any other system or component is counted and dropped;
commands and setpoints go to that autopilot only (and ``run_live`` answers only its address).
The autopilot's HEARTBEAT says how to take and hand back control:

* PX4: MAV_CMD_DO_SET_MODE to Offboard at detection, to Hold (or Position) at the end;
* ArduPilot (ArduCopter): to GUIDED_NOGPS, which flies SET_ATTITUDE_TARGET, and back to the mode
  it was flying in (or LOITER / ALT_HOLD, ``[vehicle]`` of params/pipeline.toml); only once
  GUID_OPTIONS has bit 3 set (thrust read as thrust, not as a climb rate);
* any other autopilot: monitor only (detection, CRI, status; no command, no setpoint), said at
  start-up on the console and in STATUSTEXT.

Detection is armed only while the vehicle is armed and in the air (HEARTBEAT, EXTENDED_SYS_STATE,
SYS_STATUS) and the IMU and attitude streams are fast enough (``crp_onboard.stream_health``);
each change is said at once (console and STATUSTEXT). A recovery under way is aborted if the
vehicle reports landed or disarmed.

What it reads: HIGHRES_IMU, ATTITUDE_QUATERNION (preferred) or ATTITUDE, paired by time stamp
(``crp_onboard.pairing``); HEARTBEAT, EXTENDED_SYS_STATE, SYS_STATUS; PARAM_VALUE of the hover
thrust (PX4 MPC_THR_HOVER, ArduCopter MOT_THST_HOVER) and ArduCopter's GUID_OPTIONS. What it
sends, per IMU sample: CRP_STATUS (crp dialect; what the SITL's lockstep waits for) and, unless
switched off, NAMED_VALUE_FLOAT mirrors ``crp_flag``, ``crp_cri``, ``crp_phase`` for ground
stations without the dialect (at 10 Hz, and at once when the flag or the phase changes); at
each event a STATUSTEXT; SET_ATTITUDE_TARGET (on PX4 the benign stream while idle, recovery
setpoints while recovering); COMMAND_LONG MAV_CMD_DO_SET_MODE at detection and at completion;
at start-up MAV_CMD_SET_MESSAGE_INTERVAL for the three input streams at 200 Hz and
EXTENDED_SYS_STATE at 5 Hz, and PARAM_REQUEST_READs; its own HEARTBEAT as
MAV_TYPE_ONBOARD_CONTROLLER.
"""

from __future__ import annotations

import math
import select
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from bridge.dialect import load as load_dialect
from bridge.links import open_link
from bridge.signing import signing_from_args
from bridge.statustext import StatusTextSender
from bridge.tlog import TlogWriter
from crp_onboard.messages import RECOVERING, AttitudeSetpoint
from crp_onboard.pairing import Pairer
from crp_onboard.params import PipelineParams, load_params
from crp_onboard.pipeline import Pipeline, StepOutput
from crp_onboard.stream_health import (
    BEFORE_ATTITUDE,
    NON_FINITE,
    REPEATED,
    STALE_ATTITUDE,
    WRONG_SOURCE,
    StreamHealth,
)
from crp_onboard.vehicle_state import ARDUCOPTER_NUMBERS, Autopilot, Notice, VehicleState

SAMPLE_INTERVAL_US = 5000  # the 200 Hz the pipeline is designed for
INPUT_STREAMS = (
    (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, SAMPLE_INTERVAL_US),
    (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, SAMPLE_INTERVAL_US),
    (mavlink.MAVLINK_MSG_ID_ATTITUDE, SAMPLE_INTERVAL_US),
    (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200_000),  # the landed state, 5 Hz
)
PX4_MAIN = {"offboard": (6, 0), "position": (3, 0), "hold": (4, 3)}  # PX4 (main, sub) modes
HOVER_PARAM = {Autopilot.PX4: "MPC_THR_HOVER", Autopilot.ARDUPILOT: "MOT_THST_HOVER"}
GUID_OPTIONS_THRUST = 8  # ArduCopter GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust
PARAM_RETRY_US = 1_000_000  # re-ask an unanswered parameter after 1 s
MAV_TYPE_ONBOARD_CONTROLLER = mavlink.MAV_TYPE_ONBOARD_CONTROLLER
MAV_AUTOPILOT_INVALID = mavlink.MAV_AUTOPILOT_INVALID
MAV_STATE_ACTIVE = mavlink.MAV_STATE_ACTIVE
MAV_COMP_ID_ONBOARD_COMPUTER = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
# SET_ATTITUDE_TARGET type_mask: ignore body roll, pitch, yaw rates (the attitude is used)
IGNORE_RATES = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)  # fmt: skip
IGNORE_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
MODE_RETRY_US = 50_000  # repeat an unacknowledged or rejected mode request after 50 ms
# NAMED_VALUE_FLOAT mirrors for ground stations: 10 Hz, and at once when flag or phase change
# (at 200 Hz the three would take 16 kB/s of the link, more than CRP_STATUS and setpoints)
MIRROR_INTERVAL_US = 100_000
_READ = frozenset({"HEARTBEAT", "HIGHRES_IMU", "ATTITUDE_QUATERNION", "ATTITUDE",
                   "EXTENDED_SYS_STATE", "SYS_STATUS", "COMMAND_ACK", "PARAM_VALUE"})  # fmt: skip
# the vehicle can no longer be commanded through a recovery
_GROUNDED = (mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_LANDING)


@dataclass
class OnboardOptions:
    system_id: int = 1  # the vehicle's system id (a companion shares it)
    component_id: int = MAV_COMP_ID_ONBOARD_COMPUTER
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
    """MAVLink in, MAVLink out, the pipeline in between (see module docstring).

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
        self.texts = StatusTextSender(self.mav)  # long texts in MAVLink 2 chunks, whole
        self.params = params
        vp = params.vehicle
        self.vehicle = VehicleState(
            vp, self.opt.target_system or self.opt.system_id, self.opt.target_component
        )
        self.stream = StreamHealth(vp.min_rate)
        self._new_pipeline()
        self.hover_thrust_known = False
        self.guided_thrust: bool | None = None  # ArduCopter GUID_OPTIONS bit 3, once read
        self._params_asked_usec: int | None = None
        self.detection_off: str | None = "no autopilot HEARTBEAT yet"
        self.timeline = Timeline()
        self._next_heartbeat_usec = 0
        # Mode switching: the mode asked for, whether the autopilot has accepted it, and when
        # it was last asked (µs); a rejected or unanswered request is repeated.
        self.wanted_mode: str | None = None
        self.mode_accepted = True
        self._mode_asked_usec = 0
        self.prior_mode: int | None = None  # ArduCopter: the custom mode flown before takeover
        self._last_imu_usec = -1
        self._last_status = None  # the CRP_STATUS of the newest sample, to answer repeats
        self._mirrored: tuple | None = None  # (time µs, flag, phase) of the last mirrors sent
        # the message ids this core reads (a link may leave the others undecoded,
        # bridge.framing); ATTITUDE leaves once ATTITUDE_QUATERNION has been seen
        self.wanted_ids: set[int] = {getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in _READ}

    def _new_pipeline(self) -> None:
        self.pipeline = Pipeline(self.params)
        self.pipeline.detection_armed = False
        age = round(self.params.vehicle.max_attitude_age * 1e6)
        self.pairer = Pairer(max_age_us=age)
        self._paired_counts = (0, 0)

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
        return ap is Autopilot.PX4 or (ap is Autopilot.ARDUPILOT and self.guided_thrust is True)

    # ----- input --------------------------------------------------------------------------
    def handle(self, msg) -> list:
        """One received message → the messages to send now, in order."""
        kind = msg.get_type()
        if kind not in _READ:
            return []  # telemetry this process does not use (often left undecoded)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            return self._heartbeat(msg, src)
        if src != self.vehicle.target:
            if kind in ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "ATTITUDE"):
                self.stream.dropped[WRONG_SOURCE] += 1
            else:
                self.timeline.counts[f"{kind} from another system/component"] += 1
            return []
        if kind == "HIGHRES_IMU":
            accel = (msg.xacc, msg.yacc, msg.zacc)
            gyro = (msg.xgyro, msg.ygyro, msg.zgyro)
            if not all(map(math.isfinite, accel + gyro)):
                self.stream.dropped[NON_FINITE] += 1
                return []
            t = int(msg.time_usec)
            if t <= self._last_imu_usec:
                # A repeat (the SITL's lockstep re-sends an unanswered sample) or a time stamp
                # that went backwards: answer with the last status, never process it again.
                self.stream.dropped[REPEATED] += 1
                return [self._last_status] if self._last_status is not None else []
            self._last_imu_usec = t
            self.stream.imu(t)
            samples = self.pairer.imu(t, accel, gyro)
        elif kind == "ATTITUDE_QUATERNION":
            self.wanted_ids.discard(mavlink.MAVLINK_MSG_ID_ATTITUDE)
            self.stream.attitude(int(msg.time_boot_ms) * 1000)
            samples = self.pairer.attitude_quaternion(
                int(msg.time_boot_ms), (msg.q1, msg.q2, msg.q3, msg.q4)
            )
        elif kind == "ATTITUDE":
            if self.pairer.quaternion_seen:
                return []
            self.stream.attitude(int(msg.time_boot_ms) * 1000)
            samples = self.pairer.attitude_euler(int(msg.time_boot_ms), msg.roll, msg.pitch,
                                                 msg.yaw)  # fmt: skip
        else:
            return self._other(kind, msg)
        self._count_unpaired()
        out: list = []
        for s in samples:
            out += self._process(s)
        return out

    def _count_unpaired(self) -> None:
        unpaired, stale = self.pairer.unpaired, self.pairer.stale
        before, old = self._paired_counts
        if unpaired != before:
            self.stream.dropped[BEFORE_ATTITUDE] += unpaired - before
        if stale != old:
            self.stream.dropped[STALE_ATTITUDE] += stale - old
        self._paired_counts = (unpaired, stale)

    def _heartbeat(self, msg, src) -> list:
        was_known, provisional = self.vehicle.known, self.vehicle.target
        now = self._last_imu_usec if self._last_imu_usec >= 0 else None
        notices = self.vehicle.heartbeat(*src, msg.type, msg.autopilot, msg.base_mode,
                                         msg.custom_mode, now)  # fmt: skip
        out = self._say(notices, now or 0)
        if not was_known and self.vehicle.known:
            if self.vehicle.target != provisional:  # samples so far were not this autopilot's
                self._new_pipeline()
                self._last_imu_usec = -1
            out += self._startup_requests()
        return out

    def _other(self, kind: str, msg) -> list:
        v = self.vehicle
        if kind == "EXTENDED_SYS_STATE":
            v.extended_sys_state(msg.landed_state)
        elif kind == "SYS_STATUS":
            v.sys_status(msg.onboard_control_sensors_present,
                         msg.onboard_control_sensors_enabled,
                         msg.onboard_control_sensors_health)  # fmt: skip
        elif kind == "COMMAND_ACK":
            if msg.command == mavlink.MAV_CMD_DO_SET_MODE and self.wanted_mode is not None:
                self.mode_accepted = msg.result == mavlink.MAV_RESULT_ACCEPTED
                self.timeline.counts[f"mode {self.wanted_mode} ack {msg.result}"] += 1
        elif kind == "PARAM_VALUE":
            return self._param_value(msg)
        return []

    def _param_value(self, msg) -> list:
        pid = msg.param_id
        if pid == HOVER_PARAM.get(self.vehicle.autopilot) and 0.05 <= msg.param_value <= 0.95:
            self.pipeline.hover_thrust = float(msg.param_value)
            self.hover_thrust_known = True
        elif pid == "GUID_OPTIONS" and self.vehicle.autopilot is Autopilot.ARDUPILOT:
            known = self.guided_thrust is not None
            self.guided_thrust = bool(int(msg.param_value) & GUID_OPTIONS_THRUST)
            if not self.guided_thrust and not known:
                text = "CRP: GUID_OPTIONS bit 3 off: MONITOR ONLY"
                return self._say([Notice(text, 2)], max(self._last_imu_usec, 0))
        return []

    def _process(self, s) -> list:
        """One paired sample through the gate and the pipeline."""
        t = s.time_usec
        out: list = []
        reason = self.vehicle.gate(t) or self.stream.problem()
        if reason != self.detection_off:
            self.detection_off = reason
            if reason is None:
                out += self._say([Notice("CRP: detection armed")], t)
            else:
                grave = not reason.startswith(("disarmed", "on the ground", "in the air for"))
                out += self._say([Notice(f"CRP: detection off, {reason}", 4 if grave else 6)], t)
        self.pipeline.detection_armed = reason is None
        v = self.vehicle
        abort = None
        if self.recovering and (v.armed is False or v.landed_state in _GROUNDED):
            abort = "CRP: aborted, vehicle " + ("disarmed" if v.armed is False else "landed")
        self.stream.samples_used += 1
        out += self._retry_params(t)
        return out + self._on_output(self.pipeline.step(s, abort), s.q)

    def _say(self, notices: list[Notice], t: int) -> list:
        out = []
        for n in notices:
            self.timeline.events.append((t, n.text))
            out.extend(self.texts.messages(n.severity, n.text))
        return out

    # ----- output -------------------------------------------------------------------------
    @property
    def recovering(self) -> bool:
        """True between a detection and the end of its recovery."""
        return self.pipeline.reorientation.phase in RECOVERING

    def _param_requests(self) -> list:
        sysid, comp = self.target
        names = []
        if self.vehicle.autopilot in HOVER_PARAM and not self.hover_thrust_known:
            names.append(HOVER_PARAM[self.vehicle.autopilot])
        if self.vehicle.autopilot is Autopilot.ARDUPILOT and self.guided_thrust is None:
            names.append("GUID_OPTIONS")
        return [self.mav.param_request_read_encode(sysid, comp, n.encode(), -1) for n in names]

    def _retry_params(self, t: int) -> list:
        if self._params_asked_usec is None:
            self._params_asked_usec = t
        elif t - self._params_asked_usec >= PARAM_RETRY_US:
            self._params_asked_usec = t
            return self._param_requests()
        return []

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
        return out + self._param_requests()

    def _on_output(self, o: StepOutput, q_now=None) -> list:
        st = o.status
        t = st.time_usec
        tl = self.timeline
        tl.samples += 1
        out = []
        if t >= self._next_heartbeat_usec:
            self._next_heartbeat_usec = t - t % 1_000_000 + 1_000_000
            out.append(
                self.mav.heartbeat_encode(
                    MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE
                )
            )
        if o.detected is not None:
            tl.detect_usec = t
        if o.characterized is not None:
            tl.cri = o.characterized.cri
        for ph in o.phases:
            tl.events.append((ph.time_usec, ph.text))
            out.extend(self.texts.messages(ph.severity, ph.text))
        commanding = self.commanding
        sysid, comp = self.target
        sp = o.setpoint
        if (sp is None and q_now is not None and self.vehicle.autopilot is Autopilot.PX4
                and any(m.mode == "offboard" for m in o.modes)):  # fmt: skip
            # PX4 enters Offboard only with a live setpoint stream, and the benign stream may
            # not have started yet (the autopilot became known after the first samples): the
            # benign setpoint of this sample, the attitude it has at hover thrust, goes first
            sp = AttitudeSetpoint(t, q_now, None, self.pipeline.hover_thrust, recovery=False)
        if sp is not None and commanding:
            # ArduCopter needs no setpoint stream before GUIDED_NOGPS: only from detection on
            ardupilot = self.vehicle.autopilot is Autopilot.ARDUPILOT
            if not (ardupilot and not sp.recovery and not self.recovering):
                if sp.recovery and tl.first_recovery_setpoint_usec is None:
                    tl.first_recovery_setpoint_usec = t
                out.append(self._setpoint(sp, t, sysid, comp))
        # The mode request goes after the setpoint of the same sample: PX4 enters offboard only
        # with a live setpoint stream, and this one may be the first.
        for m in o.modes:
            if not commanding:
                tl.counts[f"mode {m.mode} not sent (monitor only)"] += 1
                continue
            guided_nogps = self.vehicle.custom_mode == ARDUCOPTER_NUMBERS["GUIDED_NOGPS"]
            if m.mode == "offboard" and self.vehicle.autopilot is Autopilot.ARDUPILOT:
                self.prior_mode = self.prior_mode if guided_nogps else self.vehicle.custom_mode
            self.wanted_mode, self.mode_accepted = m.mode, False
            out.append(self._mode_command(t))
        if (commanding and self.wanted_mode is not None and not self.mode_accepted
                and t - self._mode_asked_usec >= MODE_RETRY_US):  # fmt: skip
            out.append(self._mode_command(t))
        e_n = [float(x) for x in st.wall_normal]
        self._last_status = self.mav.crp_status_encode(
            t, float(st.cri), e_n, int(st.collision), int(st.phase)
        )
        out.append(self._last_status)
        if self.opt.named_value_float:
            last = self._mirrored
            if (last is None or t - last[0] >= MIRROR_INTERVAL_US
                    or (st.collision, st.phase) != last[1:]):  # fmt: skip
                self._mirrored = (t, st.collision, st.phase)
                ms = (t // 1000) & 0xFFFFFFFF
                nvf = self.mav.named_value_float_encode
                out.append(nvf(ms, b"crp_flag", float(st.collision)))
                out.append(nvf(ms, b"crp_cri", float(st.cri)))
                out.append(nvf(ms, b"crp_phase", float(st.phase)))
        return out

    def _setpoint(self, sp, t: int, sysid: int, comp: int):
        q = sp.q if sp.q is not None else (1.0, 0.0, 0.0, 0.0)
        rates = sp.body_rates if sp.body_rates is not None else (0.0, 0.0, 0.0)
        mask = IGNORE_RATES if sp.q is not None else IGNORE_ATTITUDE
        return self.mav.set_attitude_target_encode(
            (t // 1000) & 0xFFFFFFFF, sysid, comp, mask, [float(x) for x in q],
            float(rates[0]), float(rates[1]), float(rates[2]), float(sp.thrust))  # fmt: skip

    def _mode_command(self, t: int):
        """MAV_CMD_DO_SET_MODE for :attr:`wanted_mode`, in the autopilot's own numbers."""
        self._mode_asked_usec = t
        self.timeline.counts[f"mode {self.wanted_mode} requests"] += 1
        sysid, comp = self.target
        custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.vehicle.autopilot is Autopilot.ARDUPILOT:
            if self.wanted_mode == "offboard":
                number = ARDUCOPTER_NUMBERS["GUIDED_NOGPS"]
            else:
                number = self.vehicle.handback_custom_mode(self.prior_mode)
            return self.mav.command_long_encode(sysid, comp, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                                custom, number, 0, 0, 0, 0, 0)  # fmt: skip
        main, sub = PX4_MAIN[self.wanted_mode]
        return self.mav.command_long_encode(sysid, comp, mavlink.MAV_CMD_DO_SET_MODE, 0, custom,
                                            main, sub, 0, 0, 0, 0)  # fmt: skip


def describe(timeline: Timeline) -> str:
    """The console timeline: events relative to detection, CRI and response time."""
    lines = []
    t0 = timeline.detect_usec
    for t, text in timeline.events:
        rel = f"t_D{(t - t0) / 1000:+7.1f} ms" if t0 is not None else f"{t / 1e6:9.3f} s"
        lines.append(f"  {rel}  {text}")
    if t0 is not None and timeline.first_recovery_setpoint_usec is not None:
        dt = (timeline.first_recovery_setpoint_usec - t0) / 1000
        lines.append(f"  first recovery setpoint {dt:.1f} ms after detection")
    return "\n".join(lines)


def run_live(url: str, params: PipelineParams, options: OnboardOptions,
             tlog: str | None = None, duration: float | None = None) -> Timeline:  # fmt: skip
    """Serve the pipeline on ``url`` until interrupted (or ``duration`` s of wall time)."""
    core = OnboardCore(params, options)
    link = open_link(url, core.dialect, options.system_id, options.component_id, options.quiet)
    link.wanted = core.wanted_ids  # decode only what the core reads (bridge.framing)
    if options.signing is not None:
        from bridge.signing import apply

        apply(link.parser, options.signing, sign_outgoing=False)  # nothing unsigned gets in
    if not options.quiet:
        signed = ", MAVLink 2 signing on" if options.signing is not None else ""
        print(f"crp onboard: listening on {url}{signed}", file=sys.stderr, flush=True)
    writer = TlogWriter(_tlog_path(tlog)) if tlog else None
    dropped: Counter = Counter()
    end = math.inf if duration is None else time.monotonic() + duration
    printed = 0
    last_sample = time.monotonic()
    samples_seen = 0
    warned = False
    stale_after = params.reorientation.stale_after
    try:
        while time.monotonic() < end:
            fd = link.fileno()
            if fd is not None:
                select.select([fd], [], [], 0.05)
            for msg in link.receive(dropped):
                now_us = int(time.time() * 1e6)
                if writer:
                    writer.write(now_us, msg.get_msgbuf())
                replies = core.handle(msg)
                if (
                    link.peer is None
                    and core.vehicle.known
                    and core.vehicle.is_autopilot(msg.get_srcSystem(), msg.get_srcComponent())
                ):
                    link.pin(link.sender)  # from now on, answer the autopilot's address only
                for reply in replies:
                    buf = reply.pack(core.mav)
                    link.write(buf)
                    if writer:
                        writer.write(now_us, buf)
            # The watchdog of the live link: samples that stop mid-recovery are said at once
            # (the core aborts when they resume, from their time stamps).
            now = time.monotonic()
            if core.timeline.samples != samples_seen:
                samples_seen, last_sample, warned = core.timeline.samples, now, False
            elif core.recovering and not warned and now - last_sample > stale_after:
                warned = True
                text = f"CRP: IMU stopped {1e3 * (now - last_sample):.0f} ms, not commanding"
                for m in core.texts.messages(2, text):
                    buf = m.pack(core.mav)
                    link.write(buf)
                    if writer:
                        writer.write(int(time.time() * 1e6), buf)
                core.timeline.events.append((core.pipeline.status.time_usec, text))
            if not options.quiet and len(core.timeline.events) > printed:
                for t, text in core.timeline.events[printed:]:
                    print(f"[onboard {t / 1e6:9.3f} s] {text}", file=sys.stderr)
                printed = len(core.timeline.events)
    except KeyboardInterrupt:
        pass
    finally:
        link.close()
        if writer:
            writer.close()
    core.timeline.counts.update(dropped)
    if not options.quiet:
        st = core.stream
        print(f"crp onboard: HIGHRES_IMU {st.imu_received} at {st.imu_rate_hz:.0f} Hz, attitude "
              f"{st.attitude_received} at {st.attitude_rate_hz:.0f} Hz; {st.samples_used} samples "
              "used", file=sys.stderr)  # fmt: skip
        drops = {**dict(st.dropped), **dict(core.timeline.counts)}
        if drops:
            print(f"crp onboard: dropped or repeated input, and requests: {drops}",
                  file=sys.stderr)  # fmt: skip
    return core.timeline


def _tlog_path(tlog: str) -> Path:
    """A directory (or a path ending in /) gets a file named by the start time."""
    p = Path(tlog)
    if tlog.endswith("/") or p.is_dir():
        p.mkdir(parents=True, exist_ok=True)
        return p / time.strftime("crp-onboard-%Y%m%d-%H%M%S.tlog")
    return p


def spawn(url: str, *args: str, timeout: float = 60.0):
    """Start ``crp onboard --connect url ARGS`` (the one next to this interpreter) as a separate
    process and return it once it listens; its stderr stays a pipe."""
    import subprocess

    crp = Path(sys.executable).with_name("crp")
    cmd = [str(crp), "onboard", "--connect", url, *args]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    lines: list[str] = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            raise RuntimeError(f"crp onboard exited: {''.join(lines)}")
        lines.append(line)
        if "listening on" in line:
            return proc
    proc.kill()
    raise RuntimeError(f"crp onboard did not start: {''.join(lines)}")


def _stop_on_sigterm() -> None:
    """SIGTERM (systemd's stop, ``kill``) ends the process as Ctrl-C does: tlog closed."""
    import signal

    def stop(_signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)


def run(args) -> int:
    """``crp onboard`` from parsed arguments."""
    _stop_on_sigterm()
    params = load_params(args.params)
    if args.no_characterization:
        params.characterization.enabled = False
    if args.lever_arm:
        params.identification.lever_arm = True
    options = OnboardOptions(
        system_id=args.system_id,
        component_id=args.component_id,
        named_value_float=not args.no_named_value_float,
        quiet=args.quiet,
        signing=signing_from_args(args.signing_key, args.signing_link_id),
        target_system=args.target_system,
        target_component=args.target_component,
    )
    if not args.quiet:
        print(f"crp onboard: pipeline {params.source}; MAVLink on {args.connect} as "
              f"{options.system_id}:{options.component_id}", file=sys.stderr)  # fmt: skip
    timeline = run_live(args.connect, params, options, args.tlog, args.duration)
    if not args.quiet:
        print(f"crp onboard: {timeline.samples} samples; {describe(timeline) or 'no collision'}",
              file=sys.stderr)  # fmt: skip
    return 0
