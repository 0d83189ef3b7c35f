"""One SITL flight with a companion, recorded: the loop the end-to-end tests, ``crp demo`` and
the recovery Monte Carlo share.

The companion is either a separate process listening on a UDP port (``crp onboard``; the server
then runs in lockstep and sends to that port), or the onboard process's core in this process
over a :class:`bridge.links.InProcessLink` (free-running clock, no sockets: the same frames,
faster), or none (the vehicle flies on, unaware of the collision, as in Chapter 3). Everything
the companion sends is recorded as the server received it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sitl.classify import classify, inclination_many
from sitl.control.gains import load_controllers
from sitl.rotations import quat_rotate_many
from sitl.server.server import ServerOptions, SitlServer, personality
from sitl.server.sitl_scenario import load_sitl_scenario
from sitl.trial import CLASSIFY_WINDOW
from sitl.vehicle import load_vehicle


@dataclass
class Flight:
    """A recorded flight: per-sample state (NED/FRD, SI) and what the companion sent."""

    scenario: str
    t: list = field(default_factory=list)  # s
    state: list = field(default_factory=list)  # simulator state vectors
    mode: list = field(default_factory=list)  # PX4 mode name per sample
    status: list = field(default_factory=list)  # CRP_STATUS as received, in order
    setpoints: list = field(default_factory=list)  # SET_ATTITUDE_TARGET as received
    first_contact: float = math.nan  # s
    wall_normal: np.ndarray = field(default_factory=lambda: np.array([-1.0, 0.0, 0.0]))
    server: SitlServer | None = None

    @property
    def quaternions(self) -> np.ndarray:
        return np.array(self.state)[:, 6:10]

    @property
    def positions(self) -> np.ndarray:
        return np.array(self.state)[:, 0:3]

    def tilt(self) -> np.ndarray:
        """Angle (rad) between the thrust axis and straight up, per sample."""
        q = self.quaternions
        up = quat_rotate_many(q, np.tile([0.0, 0.0, -1.0], (len(q), 1)))
        return np.arccos(np.clip(-up[:, 2], -1.0, 1.0))

    def zeta(self) -> np.ndarray:
        """Inclination ζ (rad) by (3.1), per sample."""
        return inclination_many(self.quaternions, self.wall_normal)

    def category(self) -> str:
        """§3.4's response category from ζ after the first contact (as ``run_trial`` does)."""
        if math.isnan(self.first_contact):
            return "none"
        t = np.array(self.t)
        sel = (t >= self.first_contact) & (t <= self.first_contact + CLASSIFY_WINDOW)
        return classify(self.zeta()[sel])

    def detection_time(self) -> float:
        """t_D (s): the first CRP_STATUS with the collision flag set."""
        return next((m.time_usec * 1e-6 for m in self.status if m.collision), math.nan)

    def cri(self) -> float:
        return next((m.cri for m in self.status if not math.isnan(m.cri)), math.nan)

    def phases(self) -> list[int]:
        return sorted({m.phase for m in self.status})


# scenario kinds that start in the air next to the wall, without the approach
AT_THE_WALL = ("collision", "state")
# s a companion process is given of the starting state, held, before such a scenario starts:
# params/pipeline.toml's detector_settle and rate_window (1 s), and a margin
PROCESS_HOLD = 1.2


def _warm_up(core, server, seconds: float, observe: float, rate: float = 200.0) -> None:
    """Give the in-process companion ``core`` ``seconds`` of the server's starting state as 200
    Hz samples before its first one (times before it): their time stamps to its stream health,
    so that its rate and settling gates see the approach a real companion has followed; and
    the last ``observe`` s of them, each one IMU-model noise draw, to its detector to learn
    from (see :func:`fly`'s ``warmup``). Only the observed samples draw noise."""
    from crp_onboard.messages import Sample

    q, _ = server.estimate
    n = round(max(seconds, observe) * rate)
    m = round(observe * rate)
    t0 = round(server.sim.t * 1e6)
    still = np.zeros(3)
    observed = iter(server.imu.samples_at_rest(server.sim, m))  # the state does not move
    for k in range(n, 0, -1):
        t = t0 - round(k * 1e6 / rate)
        if k <= m:
            imu = next(observed)
            core.warm_up(Sample(t, imu.accel, imu.gyro, q), observe=True)
        else:
            core.warm_up(Sample(t, still, still, q), observe=False)


def fly(scenario, duration: float, companion: str | None = None, seed: int = 0,
        noise: bool = True, tlog: str | None = None, params=None, ground: bool = True,
        until=None, faults: dict | None = None, signing=None, vehicle=None,
        effects: list | None = None, messages: list | None = None,
        autopilot: str = "px4", controllers=None, warmup: float = 0.0,
        estimate: bool = False, companion_hook=None,
        estimate_error: tuple | None = None) -> Flight:  # fmt: skip
    """Fly ``scenario`` (a params/sitl or params/scenarios preset or file, or a SitlScenario)
    for ``duration`` simulated seconds. ``companion``: a UDP port number as a string (lockstep
    with a process listening there), ``"inprocess"`` (the onboard core in this process, with
    ``params`` or params/pipeline.toml), or None. ``until(flight)``, if given, is asked after
    every sample and ends the flight early when it returns True. ``faults`` (in-process only):
    ``bridge.links.FaultyLink`` settings (drop, jitter, reorder, seed) between the two.
    ``vehicle`` (a ``sitl.vehicle.Vehicle``) replaces the scenario's; ``effects`` are
    ``sitl.effects.Effect`` plug-ins added to the simulator. ``messages``, if given, receives
    every message sent and received, in order, as a tlog would hold them (crp gap's logs).
    ``controllers`` (``sitl.control.gains.ControllerParams``) replaces params/controllers.toml.
    ``autopilot``: the SITL's personality, ``"px4"`` or ``"ardupilot"`` (ArduCopter).
    On a scenario that starts next to the wall (:data:`AT_THE_WALL`), a companion is given the
    approach it would have followed: an in-process one's stream gates (rate window, settling)
    see the starting state's time stamps for as long as they need (``_warm_up``; its detector
    learns from them only with ``warmup``); a process is served :data:`PROCESS_HOLD` s of the
    starting state, held (``SitlServer.step(hold=True)``), and the flight starts after them.
    ``warmup`` (s, in-process only): before the flight, the companion's collision detector
    observes that long of the starting state's 200 Hz IMU samples (each with its own noise draw
    of the SITL's IMU model) and attitude estimate, through ``CollisionIdentification.observe``
    (learning, unable to flag): a vehicle's detector has run for its whole flight before a
    scenario's start, so it meets the first sample with its recent mean and noise settled.
    ``estimate``: the controllers fly on the estimator's output from the noisy sensors (as PX4
    flies on EKF2's), not on the true state (``ServerOptions.estimate``), starting
    ``estimate_error`` (position m, velocity m/s NED) off the true state if given.
    ``companion_hook`` (in-process only), if given, is called as ``companion_hook(core,
    server)`` once both exist: studies use it to swap a node of the onboard pipeline (e.g.
    sitl.studies.away_study)."""
    sc = load_sitl_scenario(scenario) if isinstance(scenario, str) else scenario
    endpoints: tuple[str, ...] = ()
    clock = "free"
    if companion not in (None, "inprocess"):
        endpoints, clock = (f"udpout:127.0.0.1:{int(companion)}",), "lockstep"
    opts = ServerOptions(endpoints=endpoints, clock=clock, quiet=True, seed=seed, noise=noise,
                         tlog=tlog, ground=ground, signing=signing, estimate=estimate,
                         estimate_error=estimate_error,
                         personality=personality(autopilot))  # fmt: skip
    server = SitlServer(vehicle or load_vehicle(sc.vehicle), controllers or load_controllers(),
                        sc, opts,
                        effects=effects)  # fmt: skip
    if companion == "inprocess":
        from bridge.companion import OnboardCore, OnboardOptions
        from bridge.links import InProcessLink
        from crp_onboard.params import load_params

        core = OnboardCore(params or load_params(), OnboardOptions(quiet=True), server.dialect)
        link = InProcessLink(core, server.dialect)
        if faults:
            from bridge.framing import encode
            from bridge.links import FaultyLink
            from sitl.server import telemetry

            # The companion has followed the vehicle before the faults begin (a real one has
            # for the whole approach; a collision preset starts at the wall): it knows the
            # autopilot, armed and in the air, so only the collision's samples cross the faults.
            for name in ("HEARTBEAT", "EXTENDED_SYS_STATE", "SYS_STATUS"):
                link.write(encode(telemetry.build(server.mav, name, server), server.mav))
            link = FaultyLink(link, lambda: server.sample, **faults)
        server.attach(link)
        # A scenario that starts in the air next to the wall (a collision preset, crp gap's
        # logged state) skips the approach a companion has followed: its gates are given the
        # rate window and settling time of samples they need; its detector learns from them
        # only with ``warmup``. (A hover or ground start flies its own approach.)
        vp = core.params.vehicle
        history = max(vp.detector_settle, vp.rate_window) if sc.kind in AT_THE_WALL else 0.0
        if history > 0.0 or warmup > 0.0:
            _warm_up(core, server, history, warmup)
        if companion_hook is not None:
            companion_hook(core, server)
    if companion not in (None, "inprocess") and sc.kind in AT_THE_WALL:
        # a companion process has followed the approach a preset at the wall leaves out: it
        # is given PROCESS_HOLD s of the starting state, held, before the flight starts
        try:
            server.start_clock()
            while server.sim.t < PROCESS_HOLD - 1e-9:
                server.step(hold=True)
        except BaseException:
            server.close()
            raise
    flight = Flight(scenario=scenario if isinstance(scenario, str) else sc.description,
                    server=server)  # fmt: skip
    flight.wall_normal = np.asarray(server.sim.walls[0].normal, dtype=float)
    handle = server.handle

    if messages is not None:
        send = server.send

        def send_recorded(msg):
            send(msg)
            messages.append(msg)

        server.send = send_recorded

    def record(link, msg):
        if messages is not None:
            messages.append(msg)
        kind = msg.get_type()
        if kind == "CRP_STATUS":
            flight.status.append(msg)
        elif kind == "SET_ATTITUDE_TARGET":
            flight.setpoints.append(msg)
        handle(link, msg)

    server.handle = record
    flight.t.append(server.sim.t)  # the starting state is sample 0 of the record
    flight.state.append(server.sim.y.copy())
    flight.mode.append(server.cmd.mode.name)
    try:
        end = server.sim.t + duration
        while server.sim.t < end - 1e-9:
            server.step()
            flight.t.append(server.sim.t)
            flight.state.append(server.sim.y.copy())
            flight.mode.append(server.cmd.mode.name)
            if math.isnan(flight.first_contact) and server.sim.contacts:
                flight.first_contact = server.sim.contacts[0].t_start
            if until is not None and until(flight):
                break
    finally:
        server.close()
    return flight
