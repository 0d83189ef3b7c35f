"""The SITL server: the simulator and the PX4-like commander, served over MAVLink 2.

One loop iteration is one 200 Hz sample of the simulated clock:

1. send the telemetry due at this sample (HIGHRES_IMU, ATTITUDE, … at their stream rates, which
   are per link as in PX4: MAV_CMD_SET_MESSAGE_INTERVAL changes the link it came on only);
2. wait: in real time until the sample's wall-clock deadline ("free": not at all; for in-process
   runs), in lockstep until the companion's
   CRP_STATUS for this sample's HIGHRES_IMU time stamp arrives (or ``lockstep_timeout`` passes),
   handling every message that arrives meanwhile;
3. the commander computes rotor commands from the state and the setpoints received;
4. the simulator advances one sample (or the vehicle stays on the ground).

Every frame sent and every message received goes into the tlog. Input that is malformed, for
another system, or invalid (NaN, out of range) is dropped and counted by reason; it never
reaches the dynamics and never stops the server.
"""

from __future__ import annotations

import math
import select
import sys
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from bridge.dialect import load as load_dialect
from bridge.framing import encode
from bridge.links import MavlinkLink, open_link
from bridge.statustext import StatusTextSender
from bridge.tlog import TlogWriter
from sitl import kernel as kernels
from sitl.control.gains import ControllerParams
from sitl.kernel import BackgroundCompile
from sitl.rotations import yaw_from_quat
from sitl.sensors.estimator import Estimator, load_estimator_params
from sitl.sensors.imu import Imu, ImuSample
from sitl.server import ftp, telemetry
from sitl.server.command_protocol import CommandProtocol
from sitl.server.commander import Commander
from sitl.server.ground import Ground
from sitl.server.mission import MissionProtocol
from sitl.server.param_protocol import ParameterProtocol
from sitl.server.parameters import build_params
from sitl.server.px4 import PX4
from sitl.server.routing import Router
from sitl.server.setpoint_input import SetpointInput
from sitl.server.sitl_scenario import SitlScenario
from sitl.simulator import Simulator, Wall
from sitl.vehicle import Vehicle

DT = 1.0 / telemetry.SAMPLE_RATE
RESEND_INTERVAL = 0.1  # s of wall time: lockstep re-sends an unanswered sample's HIGHRES_IMU
DROP_REPORT_SAMPLES = 200  # report dropped input at most once per simulated second
BATCH_BYTES = 1200  # largest datagram of batched telemetry: below a 1500-byte Ethernet MTU
# Real time: a sample this late (s of wall time) is not caught up by running fast; the clock is
# re-based on the wall clock instead, and the lag reported (PX4 SITL's lockstep-free mode never
# races either: a client would see telemetry stamped faster than real time).
LATE_LIMIT = 0.05
# What a companion pairs into one pipeline sample: sent together, ahead of the rest.
COMPANION_INPUTS = ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "ATTITUDE")
MISSION_MESSAGES = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                    "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL",
                    "MISSION_SET_CURRENT", "MISSION_ACK")  # fmt: skip
# what changes the vehicle: with signing on, only the companion may send these
COMMANDING = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_ATTITUDE_TARGET",
                        "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
                        "PARAM_SET", "MISSION_COUNT",
                        "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL",
                        "MISSION_SET_CURRENT"})  # fmt: skip


@dataclass
class ServerOptions:
    endpoints: tuple[str, ...] = ("udpout:127.0.0.1:14540",)
    # "realtime", "lockstep", or "free": as fast as it goes, handling what has arrived (for
    # in-process runs, e.g. with a companion on a bridge.links.InProcessLink)
    clock: str = "realtime"
    # False: no ground, the vehicle cannot crash (§5.6.2's "infinite height" for recovery trials)
    ground: bool = True
    lockstep_timeout: float = 1.0  # s of wall time to wait for the companion's status
    seed: int = 0
    noise: bool = True
    # the controllers, ATTITUDE* and LOCAL_POSITION_NED on the estimator's output
    # (sitl.sensors.estimator, from the noisy IMU and motion-capture pose); False: on the true
    # state, the thesis's perfect estimation (its simulations and the Monte Carlo campaigns)
    estimate: bool = False
    # (m, m/s NED): the estimate's error at the start (estimate − truth), position and
    # velocity; None: the estimator starts on the true state. A flight that starts in the air
    # has flown on its estimate before, which is off by the filter's settled error.
    estimate_error: tuple | None = None
    tlog: str | None = None
    system_id: int = 1
    component_id: int = 1  # MAV_COMP_ID_AUTOPILOT1
    # MAVLink 2 signing (bridge.signing.Signing): everything sent is signed, nothing unsigned is
    # accepted, and setpoints, commands and PARAM_SET only from the companion's ids
    signing: object | None = None
    companion: tuple[int, int] = (1, 191)  # (system, component) of the companion computer
    quiet: bool = False
    # forward between endpoints what is not for this autopilot alone, as PX4's MAVLink
    # forwarding does (sitl.server.routing)
    forward: bool = True
    # the autopilot on the wire (sitl.server.px4.Px4Personality's methods); None: PX4
    personality: object | None = None
    # real time: serve at once on the interpreted kernel while another process compiles it
    # (sitl.kernel.BackgroundCompile); False: compile (or load the cache) before the first
    # HEARTBEAT
    compile_in_background: bool = True


class SitlServer:
    def __init__(
        self,
        vehicle: Vehicle,
        controllers: ControllerParams,
        scenario: SitlScenario,
        options: ServerOptions,
        effects: list | None = None,
    ):
        if options.clock not in ("realtime", "lockstep", "free"):
            raise ValueError(
                f"clock must be 'realtime', 'lockstep' or 'free', got {options.clock!r}"
            )
        self.opt = options
        self.dialect = load_dialect()
        self.scenario = scenario
        if scenario.collision is not None and scenario.collision.friction is not None:
            vehicle = vehicle.with_friction(scenario.collision.friction)  # e.g. fig3-6: μ_C = 0
        wall = scenario.wall if scenario.wall is not None else Wall.thesis(scenario.wall_distance)
        # effects (sitl.effects): what the thesis model leaves out, e.g. for crp gap's library
        self.sim = Simulator(vehicle, walls=[wall], effects=list(effects or []))
        # Real time cannot wait for numba's first compile (20-30 s on a fresh install): it
        # flies the interpreted kernel while another process compiles, and changes over when
        # that is done (sitl.kernel). Lockstep and free runs have no wall-clock deadline to miss
        # and compile here, at their first step.
        self.compile: BackgroundCompile | None = None
        self.warm_up_seconds = 0.0
        if options.clock == "realtime":
            if options.compile_in_background and not kernels.cache_is_warm():
                self.compile = BackgroundCompile()
            else:
                self.warm_up_seconds = _warm_kernel(vehicle, wall)
        self.cmd = Commander(self.sim, controllers)
        self.personality = options.personality or PX4
        attach = getattr(self.personality, "attach", None)
        if attach is not None:  # the personality follows the vehicle's mode changes
            attach(self.cmd)
        lost = getattr(self.personality, "setpoint_lost", None)
        if lost is not None:  # what the autopilot does when the setpoint stream stops
            self.cmd.on_setpoint_lost = lambda: lost(self.cmd)
        self.params = build_params(self.cmd)
        adapt = getattr(self.personality, "adapt_params", None)
        if adapt is not None:  # the parameter names this autopilot uses instead (ArduCopter)
            adapt(self.params, self.cmd, self)
        self.imu = Imu(vehicle.imu, seed=options.seed, noise=options.noise)
        self.mav = self.dialect.MAVLink(
            None, srcSystem=options.system_id, srcComponent=options.component_id
        )
        self.links: list[MavlinkLink] = [
            open_link(url, self.dialect, options.system_id, options.component_id)
            for url in options.endpoints
        ]
        if options.signing is not None:
            from bridge.signing import apply

            apply(self.mav, options.signing)
            for link in self.links:
                apply(link.parser, options.signing, sign_outgoing=False)
        self.texts = StatusTextSender(self.mav)
        self.mission = MissionProtocol(self.mav, self.send, self.statustext)
        self.cmd.mission = self.mission
        self.router = Router((options.system_id, options.component_id))
        self.tlog = TlogWriter(options.tlog) if options.tlog else None
        # the stream rates a link starts with; a link that asks for another rate
        # (SET_MESSAGE_INTERVAL) gets its own copy, as each of PX4's MAVLink instances has its
        # own: a ground station's request on 14550 leaves the companion's link as it was
        self.rates = telemetry.StreamRates(self.dialect)
        self._link_rates: dict[int, telemetry.StreamRates] = {}  # id(link) → its own
        self.rx_link: MavlinkLink | None = None  # the link of the message being handled
        self._batches: list | None = None  # per rate group: (links, due names, frames)
        self._sending: str | None = None  # the telemetry message being batched
        self.dropped: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.faults: Counter[str] = Counter()  # internal errors survived (should stay empty)
        self.sample = 0
        self.epoch_us = int(time.time() * 1e6)  # SYSTEM_TIME's Unix time at boot
        self.rotor_cmd = np.zeros(4)
        self.answered_usec = -1  # time_usec of the newest CRP_STATUS
        self.lockstep_timeouts = 0
        self.lockstep_resends = 0
        self.late_resyncs = 0  # real time: how often the clock fell behind and was re-based
        self.largest_lag = 0.0  # s of wall time, the most it fell behind
        self._reported: Counter[str] = Counter()  # dropped input already reported
        self.ground = Ground(self.sim, self.cmd, options.ground, self.statustext)
        self.parameters = ParameterProtocol(self.params, self.mav, self.send, self.statustext,
                                            self.dropped)  # fmt: skip
        self.commands = CommandProtocol(self)
        self.setpoints = SetpointInput(self.cmd, lambda: self.sim.t, self.dropped)
        # messages addressed to a system (target_system), and what handles each
        self._targeted = {
            "COMMAND_LONG": self.commands.command,
            "COMMAND_INT": self.commands.command,
            "SET_MODE": self.commands.set_mode,
            "SET_ATTITUDE_TARGET": self._attitude_target,
            "SET_POSITION_TARGET_LOCAL_NED": self._position_target,
            "SET_POSITION_TARGET_GLOBAL_INT": self._position_target,
            "PARAM_REQUEST_LIST": self.parameters.request_list,
            "PARAM_REQUEST_READ": self.parameters.request_read,
            "PARAM_SET": self.parameters.set,
            "FILE_TRANSFER_PROTOCOL": lambda m: ftp.handle(self, m),
            **{kind: self._mission for kind in MISSION_MESSAGES},
        }
        self._wall_deadline = time.perf_counter() + DT
        scenario.apply(self)
        self.estimator: Estimator | None = None
        if options.estimate:
            self.estimator = Estimator(load_estimator_params(), self.sim.model.gravity, DT,
                                       seed=options.seed, noise=options.noise)  # fmt: skip
            p, v = self.sim.y[0:3], self.sim.velocity
            if options.estimate_error is not None:
                p, v = p + np.asarray(options.estimate_error[0]), v + options.estimate_error[1]
            self.estimator.reset(p, v, self.sim.y[6:10])
        self.imu_sample = self._sample_imu()
        est = self.estimator
        if est is not None:
            # The first step() reads the IMU again at this same time and is the sample the reset
            # state is given at: filtered here as well, this one would be predicted a sample
            # ahead of a fix of now, and every flight would start on that glitch (1 cm and
            # 4 cm/s at 2.4 m/s, half a second before a collision). Only its rates are shown.
            est.show_rates(self.imu_sample.gyro)
            self.cmd.estimated = (est.position, est.velocity, est.q, est.rates)
        self.estimate = self._estimate()

    # ----- output ------------------------------------------------------------------------
    def send(self, msg) -> None:
        """Send to every link (at once, or with the sample's batch to the links it is due on)
        and record in the tlog."""
        buf = encode(msg, self.mav)
        if self.tlog:
            self.tlog.write(self.epoch_us + round(self.sim.t * 1e6), buf)
        if self._batches is None:
            self._write(buf)
            return
        for links, due, batch in self._batches:
            if self._sending not in due:
                continue
            if len(batch) + len(buf) > BATCH_BYTES:
                self._write(bytes(batch), links)
                batch.clear()
            batch += buf

    def _write(self, buf: bytes, links=None) -> None:
        for link in self.links if links is None else links:
            link.write(buf)

    def rates_of(self, link, own: bool = False) -> telemetry.StreamRates:
        """The stream rates of ``link`` (None: the starting ones); ``own``: its own copy,
        made now if it has none (to change it)."""
        if link is None:
            return self.rates
        rates = self._link_rates.get(id(link))
        if rates is None and own:
            rates = self._link_rates[id(link)] = telemetry.StreamRates(self.dialect)
            rates.every = dict(self.rates.every)
        return rates if rates is not None else self.rates

    def statustext(self, severity: int, text: str) -> None:
        """Say ``text`` whole (chunked over several STATUSTEXTs if long) and on the console."""
        for msg in self.texts.messages(severity, text):
            self.send(msg)
        if not self.opt.quiet:
            print(f"[sitl {self.sim.t:8.3f} s] {text}", file=sys.stderr)

    def _send_due(self) -> None:
        # The companion's inputs (HIGHRES_IMU and the attitude) go first, in one datagram, so
        # that a lockstep companion starts on them while the rest is built; the rest of the
        # sample follows in a second datagram, as PX4's mavlink module packs its UDP datagrams
        # (MAVLink parsers read any number of frames from one).
        # Each message is built (and recorded) once, and goes to the links it is due on.
        groups: dict[int, tuple] = {}
        for link in self.links:
            rates = self.rates_of(link)
            groups.setdefault(id(rates), (rates, []))[1].append(link)
        if not groups:  # no link (an in-process study): built for the tlog and its recorders
            groups[id(self.rates)] = (self.rates, [])
        dues = [(links, set(rates.due(self.sample))) for rates, links in groups.values()]
        due = [n for n in self.rates.every if any(n in d for _, d in dues)]
        first = [n for n in COMPANION_INPUTS if n in due]
        rest = [n for n in due if n not in COMPANION_INPUTS]
        try:
            for names in (first, rest):
                self._flush_batches()
                self._batches = [(links, d, bytearray()) for links, d in dues]
                for name in names:
                    self._sending = name
                    try:
                        msg = telemetry.build(self.mav, name, self)
                    except Exception as exc:  # one bad message must not end every link
                        self._fault(f"building {name}", exc)
                        continue
                    if msg is not None:
                        self.send(msg)
        finally:
            self._flush_batches()

    def _fault(self, where: str, exc: Exception) -> None:
        """A bug met while serving: counted (``faults``, which the protocol fuzzer checks),
        said once on the console, and survived."""
        key = f"{where}: {type(exc).__name__}: {exc}"
        if not self.faults[key] and not self.opt.quiet:
            print(f"[sitl {self.sim.t:8.3f} s] internal error {key}", file=sys.stderr)
        self.faults[key] += 1

    def _flush_batches(self) -> None:
        batches, self._batches, self._sending = self._batches, None, None
        for links, _, batch in batches or ():
            if batch:
                self._write(bytes(batch), links)

    # ----- input -------------------------------------------------------------------------
    def poll(self, timeout: float) -> None:
        """Wait up to ``timeout`` s (wall) for input on any link and handle all of it."""
        sockets = [link.fileno() for link in self.links if link.fileno() is not None]
        if timeout > 0 and sockets:
            select.select(sockets, [], [], timeout)
        for link in self.links:
            for msg in link.receive(self.dropped):
                if self.tlog:
                    self.tlog.write(self.epoch_us + round(self.sim.t * 1e6), msg.get_msgbuf())
                try:
                    self.handle(link, msg)
                except Exception as exc:  # a bug on one message must not stop the vehicle
                    self.dropped[f"handler error ({type(exc).__name__})"] += 1
                    self._fault(f"handling {msg.get_type()}", exc)
                if self.opt.forward and len(self.links) > 1:
                    self._forward(link, msg)
        self.mission.tick()

    def _forward(self, source: MavlinkLink, msg) -> None:
        """Pass a received frame on to the other endpoints (sitl.server.routing's rules)."""
        others = [link for link in self.links if link is not source]
        if others and self.router.should_forward(source, msg):
            buf = msg.get_msgbuf()
            for link in others:
                link.write(buf)

    def _for_us(self, msg) -> bool:
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.opt.system_id):
            if not (self.opt.forward and len(self.links) > 1):  # else it was passed on
                self.dropped["for another system"] += 1
            return False
        return True

    def handle(self, link: MavlinkLink, msg) -> None:
        kind = msg.get_type()
        self.rx_link = link  # (a stream-rate request changes this link's rates only)
        self.received[kind] += 1
        method = self._targeted.get(kind)
        if (
            kind in COMMANDING
            and self.opt.signing is not None
            and (msg.get_srcSystem(), msg.get_srcComponent()) != self.opt.companion
        ):
            # signed, but not by the companion: with signing on only it may command
            self.dropped["command not from the companion"] += 1
            return
        if method is not None:
            if self._for_us(msg) and getattr(msg, "target_component", 0) in (
                0,
                self.opt.component_id,
            ):
                method(msg)
        elif kind == "CRP_STATUS":
            self.answered_usec = max(self.answered_usec, int(msg.time_usec))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.send(self.mav.timesync_encode(round(self.sim.t * 1e9), msg.ts1))
        elif kind == "PING" and msg.target_system == 0:
            self.send(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                           msg.get_srcComponent()))  # fmt: skip

    # ----- protocols kept here ----------------------------------------------------------
    def _attitude_target(self, msg) -> None:
        """SET_ATTITUDE_TARGET: the personality's reading (ArduCopter's GUIDED and
        GUIDED_NOGPS), else PX4's offboard setpoint."""
        own = getattr(self.personality, "attitude_target", None)
        if own is not None:
            own(self, msg)
        else:
            self.setpoints.attitude_target(msg)

    def _position_target(self, msg) -> None:
        """SET_POSITION_TARGET_*: the personality's own reading (ArduCopter's GUIDED), else
        PX4's offboard setpoint (LOCAL_NED only; PX4 SITL ignores GLOBAL_INT outside Offboard
        too, and this one flies no global offboard setpoints)."""
        own = getattr(self.personality, "position_target", None)
        if own is not None:
            own(self, msg)
        elif msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints.position_target(msg)
        else:
            self.dropped["SET_POSITION_TARGET_GLOBAL_INT (not flown by PX4 here)"] += 1
        self.flush_messages()

    def _mission(self, msg) -> None:
        own = getattr(self.personality, "mission_item", None)
        if own is not None and own(self, msg):  # ArduCopter's "fly to here" (current = 2, 3)
            self.flush_messages()
            return
        self.mission.handle(msg)
        if msg.get_type() == "MISSION_SET_CURRENT":
            self.send(telemetry.build(self.mav, "MISSION_CURRENT", self))
        self.flush_messages()

    def flush_messages(self) -> None:
        """Say what the commander and the navigator have to say (STATUSTEXT, items reached)."""
        for severity, text in self.cmd.messages:
            self.statustext(severity, text)
        self.cmd.messages.clear()
        for seq in self.cmd.nav.reached:
            self.send(self.mav.mission_item_reached_encode(seq))
        self.cmd.nav.reached.clear()

    # ----- the clock ---------------------------------------------------------------------
    @property
    def on_ground(self) -> bool:
        """Resting on the ground (``sitl.server.ground``)."""
        return self.ground.on_ground

    @on_ground.setter
    def on_ground(self, value: bool) -> None:
        self.ground.on_ground = value

    def _sample_imu(self) -> ImuSample:
        return self.ground.imu_sample(self.imu)

    def _update_estimator(self) -> None:
        """Feed this sample's IMU reading and motion-capture pose to the estimator, and hand its
        output to the commander (without an estimator the commander flies on the truth)."""
        est = self.estimator
        if est is None:
            return
        y = self.sim.y
        est.update(self.imu_sample.gyro, self.imu_sample.accel, y[0:3], yaw_from_quat(y[6:10]))
        self.cmd.estimated = (est.position, est.velocity, est.q, est.rates)

    def _estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """The attitude estimate (q body→NED, rates FRD rad/s) that ATTITUDE* report: the
        estimator's (or the true state), through the effects' ``estimate`` hooks."""
        if self.estimator is not None:
            q, w = self.estimator.q.copy(), self.estimator.rates.copy()
        else:
            q, w = self.sim.y[6:10].copy(), self.sim.y[10:13].copy()
        if self.sim.effects:
            snap = self.sim.snapshot()
            for eff in self.sim.effects:
                q, w = eff.estimate(snap, q, w)
        return np.asarray(q, dtype=float), np.asarray(w, dtype=float)

    def _advance(self) -> None:
        """Commander and physics over one sample, on the ground or in the air."""
        try:
            self.rotor_cmd = self.cmd.update(self.sim.t)
        except Exception as exc:  # a bug must not end every link: the rotors keep their command
            self._fault("the commander's update", exc)
        self.flush_messages()
        self.ground.advance(DT, self.rotor_cmd)
        self.flush_messages()  # touch-down's messages

    def step(self, hold: bool = False) -> None:
        """One 200 Hz sample (see module docstring). ``hold``: the sample is sensed, sent and
        answered as any other, but nothing moves and the estimator is not fed: the clock
        advances over the starting state (``sitl.studies.flight`` gives a companion process
        the approach a preset that starts at the wall leaves out)."""
        self.imu_sample = self._sample_imu()
        if not hold:
            self._update_estimator()
        self.estimate = self._estimate()
        self._send_due()
        self.scenario.tick(self)
        t_usec = round(self.sim.t * 1e6)
        if self.opt.clock == "lockstep":
            # Wait for the companion's CRP_STATUS of this sample. A lost datagram (or a
            # companion that is just starting) is covered by re-sending this sample's
            # HIGHRES_IMU every RESEND_INTERVAL; its time stamp lets the companion see the repeat.
            start = time.perf_counter()
            resend_at = start + RESEND_INTERVAL
            while self.answered_usec < t_usec:
                now = time.perf_counter()
                if now - start >= self.opt.lockstep_timeout:
                    self.lockstep_timeouts += 1
                    break
                if now >= resend_at:
                    self.send(telemetry.build(self.mav, "HIGHRES_IMU", self))
                    self.lockstep_resends += 1
                    resend_at = now + RESEND_INTERVAL
                # blocked in select until the answer's datagram arrives: a wake-up costs tens of
                # µs, while polling in a loop would take the core the companion needs
                self.poll(min(resend_at - now, start + self.opt.lockstep_timeout - now))
        elif self.opt.clock == "free":
            self.poll(0.0)
        else:
            if self.compile is not None:
                self._poll_compile()
            self.poll(max(0.0, self._wall_deadline - time.perf_counter()))
            while time.perf_counter() < self._wall_deadline:  # the last sub-millisecond
                pass
            lag = time.perf_counter() - self._wall_deadline
            self.largest_lag = max(self.largest_lag, lag)
            if lag > LATE_LIMIT:
                self._resync(lag)
            self._wall_deadline += DT
        if hold:
            self.sim.t += DT
        else:
            self._advance()
        self.sample += 1
        if self.sample % DROP_REPORT_SAMPLES == 0 and self.dropped != self._reported:
            self._report_drops()

    def _poll_compile(self) -> None:
        """Change over to the compiled kernel once it is ready (sitl.kernel), and say so."""
        compile_ = self.compile
        state = compile_.poll()
        if state == "compiled":
            self.compile = None
            self.statustext(6, "Physics kernel compiled: changed over from the interpreted one")
        elif state == "failed":
            self.compile = None
            self.statustext(4, "Physics kernel did not compile: running interpreted (slow)")
            print(f"crp sitl: the physics kernel did not compile ({compile_.error}); "
                  "running the interpreted kernel", file=sys.stderr)  # fmt: skip

    def _resync(self, lag: float) -> None:
        """Fallen ``lag`` s behind the wall clock: go on at real pace from now, and say so."""
        self.late_resyncs += 1
        self._wall_deadline = time.perf_counter()
        self.statustext(4, f"Simulation {lag * 1e3:.0f} ms behind real time: resuming at real "
                           "pace (the machine is busy)")  # fmt: skip

    def _report_drops(self) -> None:
        """Say what was dropped since the last report: STATUSTEXT to the clients, and console."""
        new = self.dropped - self._reported
        self._reported = Counter(self.dropped)
        summary = ", ".join(f"{n} {why}" for why, n in new.most_common())
        for msg in self.texts.messages(4, f"dropped input: {summary}"):
            self.send(msg)
        if not self.opt.quiet:
            print(f"[sitl {self.sim.t:8.3f} s] dropped input since the last report: {summary}; "
                  f"in all {dict(self.dropped)}", file=sys.stderr)  # fmt: skip

    def attach(self, link) -> None:
        """Add a link (e.g. ``bridge.links.InProcessLink`` to a companion in this process)."""
        if self.opt.signing is not None and hasattr(link, "parser"):
            from bridge.signing import apply

            apply(link.parser, self.opt.signing, sign_outgoing=False)
        self.links.append(link)

    def start_clock(self) -> None:
        """Start real-time pacing from now (call before the first :meth:`step`)."""
        self._wall_deadline = time.perf_counter() + DT

    def run(self, duration: float | None = None) -> None:
        """Serve until ``duration`` simulated seconds have passed (None: until interrupted)."""
        self.start_clock()
        end = math.inf if duration is None else self.sim.t + duration
        try:
            while self.sim.t < end - 1e-9:
                self.step()
        finally:
            self.close()

    def close(self) -> None:
        if self.compile is not None:
            self.compile.close()
        if self.tlog:
            self.tlog.close()
        for link in self.links:
            link.close()


def _warm_kernel(vehicle: Vehicle, wall: Wall, kernel=None) -> float:
    """Run every entry point of the compiled kernel (or ``kernel``) once on a throw-away
    simulator, so that numba compiles (or loads from its cache) now, and not at lift-off in
    real time. Returns the seconds it took (long only with a cold cache)."""
    start = time.perf_counter()
    sim = Simulator(vehicle, walls=[wall])
    sim.kernel = kernel if kernel is not None else kernels.compiled()
    sim.reset(position=(0.0, 0.0, -1.0))
    sim.state_derivative()
    sim.contact_state()
    sim.step(DT, np.full(4, 0.5 * (vehicle.omega_min + vehicle.omega_max)))
    return time.perf_counter() - start


def personality(name: str):
    """The autopilot the SITL speaks as: ``"px4"`` (sitl.server.px4) or ``"ardupilot"``
    (ArduCopter, sitl.server.ardupilot)."""
    if name == "px4":
        return PX4
    if name == "ardupilot":
        from sitl.server.ardupilot import ArduCopter

        return ArduCopter()
    raise ValueError(f"autopilot {name!r}: allowed px4, ardupilot")
