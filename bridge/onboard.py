"""``crp onboard``: the companion-computer process around the pipeline, over any MAVLink link.

:class:`OnboardCore` is the translation between MAVLink and the pure pipeline: it takes parsed
messages and returns the messages to send, with no clock and no I/O of its own, so that a live
flight and a replay of its tlog give the same frames. Everything time-driven (its HEARTBEAT at
1 Hz, the start-up requests) is driven by the autopilot's time stamps, not by the wall clock.

What it reads: HIGHRES_IMU, ATTITUDE_QUATERNION (preferred) or ATTITUDE, paired by time stamp
(``crp_onboard.pairing``); HEARTBEAT (the autopilot's id, and when to send the start-up
requests); PARAM_VALUE of MPC_THR_HOVER. What it sends, per IMU sample: CRP_STATUS (crp dialect;
what the SITL's lockstep waits for) and, unless switched off, NAMED_VALUE_FLOAT mirrors
``crp_flag``, ``crp_cri``, ``crp_phase`` for ground stations without the dialect; at each event a
STATUSTEXT; SET_ATTITUDE_TARGET (the benign stream while idle, recovery setpoints while
recovering); COMMAND_LONG MAV_CMD_DO_SET_MODE to offboard at detection and back at completion;
at start-up MAV_CMD_SET_MESSAGE_INTERVAL for the three input streams at 200 Hz and a
PARAM_REQUEST_READ of MPC_THR_HOVER; its own HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER.
"""

from __future__ import annotations

import math
import select
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.dialect import load as load_dialect
from bridge.links import open_link
from bridge.signing import signing_from_args
from bridge.statustext import StatusTextSender
from bridge.tlog import TlogWriter
from crp_onboard.messages import RECOVERING
from crp_onboard.pairing import Pairer
from crp_onboard.params import PipelineParams, load_params
from crp_onboard.pipeline import Pipeline, StepOutput

SAMPLE_INTERVAL_US = 5000  # the 200 Hz the pipeline is designed for
INPUT_STREAMS = (("HIGHRES_IMU", 105), ("ATTITUDE_QUATERNION", 31), ("ATTITUDE", 30))
PX4_MAIN = {"offboard": (6, 0), "position": (3, 0), "hold": (4, 3)}  # PX4 (main, sub) modes
MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE = 18, 8, 4
MAV_COMP_ID_ONBOARD_COMPUTER = 191
# SET_ATTITUDE_TARGET type_mask: ignore body roll, pitch, yaw rates (the attitude is used)
IGNORE_RATES = 0b0000_0111
MODE_RETRY_US = 50_000  # repeat an unacknowledged or rejected mode request after 50 ms


@dataclass
class OnboardOptions:
    system_id: int = 1  # the vehicle's system id (a companion shares it)
    component_id: int = MAV_COMP_ID_ONBOARD_COMPUTER
    named_value_float: bool = True
    request_streams: bool = True
    quiet: bool = False
    signing: object | None = None  # bridge.signing.Signing: sign all, accept only signed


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
    """MAVLink in, MAVLink out, the pipeline in between (see module docstring)."""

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
        self.pipeline = Pipeline(params)
        self.pairer = Pairer()
        self.target = (self.opt.system_id, 1)  # the autopilot: (system, component)
        self.autopilot_seen = False
        self.hover_thrust_known = False
        self.timeline = Timeline()
        self._next_heartbeat_usec = 0
        # Mode switching: the mode asked for, whether the autopilot has accepted it, and when
        # it was last asked (µs); a rejected or unanswered request is repeated.
        self.wanted_mode: str | None = None
        self.mode_accepted = True
        self._mode_asked_usec = 0
        self._last_imu_usec = -1
        self._last_status = None  # the CRP_STATUS of the newest sample, to answer repeats

    # ----- input --------------------------------------------------------------------------
    def handle(self, msg) -> list:
        """One received message → the messages to send now, in order."""
        kind = msg.get_type()
        out: list = []
        if kind == "HEARTBEAT":
            if msg.autopilot != MAV_AUTOPILOT_INVALID and not self.autopilot_seen:
                self.autopilot_seen = True
                self.target = (msg.get_srcSystem(), msg.get_srcComponent())
                out += self._startup_requests()
            return out
        if kind == "COMMAND_ACK":
            if msg.command == 176 and self.wanted_mode is not None:
                self.mode_accepted = msg.result == 0  # MAV_RESULT_ACCEPTED
                self.timeline.counts[f"mode {self.wanted_mode} ack {msg.result}"] += 1
            return out
        if kind == "PARAM_VALUE":
            if msg.param_id == "MPC_THR_HOVER" and 0.05 <= msg.param_value <= 0.95:
                self.pipeline.reorientation.p.hover_thrust = float(msg.param_value)
                self.hover_thrust_known = True
            return out
        if (
            kind in ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "ATTITUDE")
            and self.autopilot_seen
            and msg.get_srcSystem() != self.target[0]
        ):
            # an autopilot forwards what other systems send (a ground station replaying a log,
            # another vehicle): only this vehicle's state is its state. (By system, not
            # component: a log's first HEARTBEAT may be a camera's or a gimbal's.)
            self.timeline.counts[f"{kind} not from this vehicle"] += 1
            return out
        if kind == "HIGHRES_IMU":
            accel = (msg.xacc, msg.yacc, msg.zacc)
            gyro = (msg.xgyro, msg.ygyro, msg.zgyro)
            if not all(map(math.isfinite, accel + gyro)):
                self.timeline.counts["non-finite HIGHRES_IMU"] += 1
                return out
            if int(msg.time_usec) <= self._last_imu_usec:
                # A repeat (the SITL's lockstep re-sends an unanswered sample) or a time stamp
                # that went backwards: answer with the last status, never process it again.
                self.timeline.counts["repeated or older HIGHRES_IMU"] += 1
                return [self._last_status] if self._last_status is not None else []
            self._last_imu_usec = int(msg.time_usec)
            samples = self.pairer.imu(int(msg.time_usec), accel, gyro)
        elif kind == "ATTITUDE_QUATERNION":
            samples = self.pairer.attitude_quaternion(
                int(msg.time_boot_ms), (msg.q1, msg.q2, msg.q3, msg.q4)
            )
        elif kind == "ATTITUDE":
            samples = self.pairer.attitude_euler(int(msg.time_boot_ms), msg.roll, msg.pitch,
                                                 msg.yaw)  # fmt: skip
        else:
            return out
        for s in samples:
            out += self._on_output(self.pipeline.step(s))
        return out

    # ----- output -------------------------------------------------------------------------
    @property
    def recovering(self) -> bool:
        """True between a detection and the end of its recovery."""
        return self.pipeline.reorientation.phase in RECOVERING

    def _startup_requests(self) -> list:
        sysid, comp = self.target
        out = []
        if self.opt.request_streams:
            for _name, msg_id in INPUT_STREAMS:
                out.append(self.mav.command_long_encode(
                    sysid, comp, 511, 0, msg_id, SAMPLE_INTERVAL_US, 0, 0, 0, 0, 0))  # fmt: skip
        out.append(self.mav.param_request_read_encode(sysid, comp, b"MPC_THR_HOVER", -1))
        return out

    def _on_output(self, o: StepOutput) -> list:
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
        sysid, comp = self.target
        sp = o.setpoint
        if sp is not None:
            if sp.recovery and tl.first_recovery_setpoint_usec is None:
                tl.first_recovery_setpoint_usec = t
            q = sp.q if sp.q is not None else np.array([1.0, 0.0, 0.0, 0.0])
            rates = sp.body_rates if sp.body_rates is not None else np.zeros(3)
            mask = IGNORE_RATES if sp.q is not None else 0b1000_0000
            out.append(self.mav.set_attitude_target_encode(
                (t // 1000) & 0xFFFFFFFF, sysid, comp, mask, [float(x) for x in q],
                float(rates[0]), float(rates[1]), float(rates[2]), float(sp.thrust)))  # fmt: skip
        # The mode request goes after the setpoint of the same sample: PX4 enters offboard only
        # with a live setpoint stream, and this one may be the first.
        for m in o.modes:
            self.wanted_mode, self.mode_accepted = m.mode, False
            out.append(self._mode_command(t))
        if (self.wanted_mode is not None and not self.mode_accepted
                and t - self._mode_asked_usec >= MODE_RETRY_US):  # fmt: skip
            out.append(self._mode_command(t))
        e_n = [float(x) for x in st.wall_normal]
        self._last_status = self.mav.crp_status_encode(
            t, float(st.cri), e_n, int(st.collision), int(st.phase)
        )
        out.append(self._last_status)
        if self.opt.named_value_float:
            ms = (t // 1000) & 0xFFFFFFFF
            out.append(self.mav.named_value_float_encode(ms, b"crp_flag", float(st.collision)))
            out.append(self.mav.named_value_float_encode(ms, b"crp_cri", float(st.cri)))
            out.append(self.mav.named_value_float_encode(ms, b"crp_phase", float(st.phase)))
        return out

    def _mode_command(self, t: int):
        """MAV_CMD_DO_SET_MODE (176) for :attr:`wanted_mode`, as PX4 numbers its modes."""
        self._mode_asked_usec = t
        self.timeline.counts[f"mode {self.wanted_mode} requests"] += 1
        main, sub = PX4_MAIN[self.wanted_mode]
        sysid, comp = self.target
        return self.mav.command_long_encode(sysid, comp, 176, 0, 1, main, sub, 0, 0, 0, 0)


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
                for reply in core.handle(msg):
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
    if not options.quiet and core.timeline.counts:
        print(f"crp onboard: dropped or repeated input: {dict(core.timeline.counts)}",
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
    )
    if not args.quiet:
        print(f"crp onboard: pipeline {params.source}; MAVLink on {args.connect} as "
              f"{options.system_id}:{options.component_id}", file=sys.stderr)  # fmt: skip
    timeline = run_live(args.connect, params, options, args.tlog, args.duration)
    if not args.quiet:
        print(f"crp onboard: {timeline.samples} samples; {describe(timeline) or 'no collision'}",
              file=sys.stderr)  # fmt: skip
    return 0
