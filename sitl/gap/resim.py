"""Closed-loop re-simulation of one logged trial: the SITL started from the logged state, with
the same autopilot set-up and the same onboard code (``crp onboard``'s core, in this process),
producing a log of the same messages (:class:`sitl.gap.flightlog.TrialLog`).

The re-simulation starts ``before_contact`` seconds before the logged first contact (or at the
log's start if that is later), from the motion-capture position and velocity, the attitude
estimate and its rates there. Its times are shifted to the real log's clock, so that both logs
can be compared sample by sample. Results are memoized by their inputs (:class:`Cache`).
"""

from __future__ import annotations

import hashlib
import math
import pickle
from dataclasses import dataclass

import numpy as np

from sitl.gap.flightlog import TrialLog, from_messages
from sitl.rotations import euler_from_quat


@dataclass(frozen=True)
class TrialSetup:
    """Everything a re-simulation of one trial depends on (picklable, hashable by content)."""

    name: str
    vehicle: str  # params/vehicles name or TOML path
    wall_normal: tuple[float, float, float]  # NED
    wall_point: tuple[float, float, float]  # m NED
    mode: str  # "attitude" or "position"
    t0: float  # s, real log time of the start
    duration: float  # s
    position: tuple[float, float, float]  # m NED at t0
    velocity: tuple[float, float, float]  # m/s NED at t0
    quaternion: tuple[float, float, float, float]
    rates: tuple[float, float, float]  # rad/s FRD
    hold_attitude: tuple[float, float, float] | None  # roll, pitch (rad), yaw rate (rad/s)
    altitude: float  # m above home held
    target: tuple[float, float, float] | None  # m NED, mode "position"
    companion: bool
    pipeline: str | None  # path of the onboard parameters, None: params/pipeline.toml

    def key(self, chosen, noise_seed) -> str:
        blob = pickle.dumps(
            (self, tuple((n, tuple(sorted(v.items()))) for n, v in chosen), noise_seed)
        )
        return hashlib.sha1(blob).hexdigest()


def setup_for(name: str, log: TrialLog, t_c: float, manifest, entry) -> TrialSetup:
    """The re-simulation set-up of one logged trial (``manifest``: sitl.gap.manifest)."""
    t0 = max(t_c - manifest.before_contact, float(max(log.imu_t[0], log.att_t[0], log.pos_t[0])))
    p = [float(np.interp(t0, log.pos_t, log.position[:, i])) for i in range(3)]
    v = [float(np.interp(t0, log.pos_t, log.velocity[:, i])) for i in range(3)]
    i = int(np.clip(np.searchsorted(log.att_t, t0 + 1e-6, side="right") - 1, 0, len(log.att_t) - 1))
    q = tuple(float(x) for x in log.quaternion[i])
    hold = None
    if manifest.mode == "attitude":
        if entry.hold_attitude_deg is not None:
            roll, pitch = (math.radians(a) for a in entry.hold_attitude_deg)
        else:
            roll, pitch, _ = euler_from_quat(np.array(q))
        hold = (float(roll), float(pitch), 0.0)
    altitude = entry.altitude if entry.altitude is not None else -p[2]
    return TrialSetup(
        name=name,
        vehicle=manifest.vehicle,
        wall_normal=tuple(manifest.wall_normal),
        wall_point=tuple(manifest.wall_point),
        mode=manifest.mode,
        t0=t0,
        duration=_rounded_up(t_c - t0 + manifest.after_contact),
        position=tuple(p),
        velocity=tuple(v),
        quaternion=q,
        rates=tuple(float(x) for x in log.rates[i]),
        hold_attitude=hold,
        altitude=float(altitude),
        target=entry.target,
        companion=manifest.companion,
        pipeline=str(manifest.pipeline) if manifest.pipeline else None,
    )


def _rounded_up(duration: float, step: float = 0.25) -> float:
    """A duration (s) rounded up to whole ``step``s: data sets of the same trials whose contact
    times differ slightly (a test's withheld effects) share their re-simulations."""
    return step * math.ceil(duration / step - 1e-9)


_VEHICLES: dict = {}


def resimulate(
    setup: TrialSetup, chosen=(), noise_seed: int | None = None, tlog: str | None = None
) -> TrialLog:
    """Fly the trial in the SITL with the candidates ``chosen`` ([(name, values)], see
    sitl.gap.candidates) and return its log. ``noise_seed`` None: perfect sensing. ``tlog``:
    also write the flight's tlog there (times from the re-simulation's start)."""
    from crp_onboard.params import load_params
    from sitl.gap.candidates import LIBRARY, Context, apply
    from sitl.server.sitl_scenario import SitlScenario
    from sitl.simulator import Wall
    from sitl.studies.flight import fly
    from sitl.vehicle import load_vehicle

    if setup.vehicle not in _VEHICLES:
        _VEHICLES[setup.vehicle] = load_vehicle(setup.vehicle)
    wall = Wall.through(setup.wall_point, setup.wall_normal)
    change = apply(Context(_VEHICLES[setup.vehicle], (wall,)), list(chosen))
    state = {
        "position": setup.position,
        "velocity": setup.velocity,
        "quaternion": setup.quaternion,
        "rates": setup.rates,
        "altitude": setup.altitude,
    }
    if noise_seed is not None:
        state = _start_uncertainty(state, noise_seed)
    for name, values in chosen:
        initial = LIBRARY[name].initial
        if initial is not None:
            state = initial(state, values)
    sc = SitlScenario(
        kind="state",
        vehicle=setup.vehicle,
        description=setup.name,
        wall=wall,
        state=state,
        hold_attitude=setup.hold_attitude,
        target=np.array(setup.target) if setup.target is not None else None,
    )
    messages: list = []
    params = load_params(setup.pipeline) if setup.companion else None
    fly(
        sc,
        setup.duration,
        companion="inprocess" if setup.companion else None,
        seed=noise_seed or 0,
        noise=noise_seed is not None,
        # with sensor noise the autopilot flies on its estimate, as a real one does, so that
        # noise changes the trajectory (and the noise band is the closed loop's)
        estimate=noise_seed is not None,
        params=params,
        vehicle=change.vehicle,
        effects=change.effects,
        messages=messages,
        tlog=tlog,
    )
    log = from_messages(setup.name, messages)
    return _shifted(log, setup.t0)


_START_STD: tuple[float, float] | None = None


def start_std() -> tuple[float, float]:
    """(m, m/s): the standard deviation of the autopilot's position and velocity estimate per
    axis, the steady state of ``sitl.sensors.estimator``'s filter: how well the logged state a
    re-simulation starts from is known."""
    global _START_STD
    if _START_STD is None:
        from sitl.sensors.estimator import Estimator, load_estimator_params
        from sitl.server.server import DT

        cov = Estimator(load_estimator_params(), 9.80665, DT)._steady_covariance()
        _START_STD = (math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1]))
    return _START_STD


def _start_uncertainty(state: dict, noise_seed: int) -> dict:
    """A noise replica's starting state: the logged one is an estimate, so each replica starts
    from a draw within the estimate's accuracy (``start_std``; from its own stream of
    ``noise_seed``). Without it, the replicas would all share the logged start, and every log's
    own estimate error at the start (a few cm/s, metres of drift-free flight later a few cm)
    would read as a systematic gap."""
    sp, sv = start_std()
    rng = np.random.default_rng(np.random.SeedSequence(noise_seed).spawn(2)[1])
    out = dict(state)
    out["position"] = tuple(np.asarray(state["position"], float) + sp * rng.standard_normal(3))
    out["velocity"] = tuple(np.asarray(state["velocity"], float) + sv * rng.standard_normal(3))
    return out


def _shifted(log: TrialLog, dt: float) -> TrialLog:
    log.imu_t = log.imu_t + dt
    log.att_t = log.att_t + dt
    log.pos_t = log.pos_t + dt
    log.servo_t = log.servo_t + dt
    if log.has_status:
        log.status = {**log.status, "t": log.status["t"] + dt}
    return log


class Cache:
    """Re-simulated logs by the hash of their inputs, in memory (and shared by every diagnosis
    given the same Cache: a test or benchmark diagnosing several data sets of the same trials
    simulates each candidate grid point once)."""

    def __init__(self) -> None:
        self._logs: dict[str, TrialLog] = {}
        self.hits = 0
        self.misses = 0

    def get(self, key: str) -> TrialLog | None:
        log = self._logs.get(key)
        if log is None:
            self.misses += 1
        else:
            self.hits += 1
        return log

    def put(self, key: str, log: TrialLog) -> None:
        self._logs[key] = log
