"""Closed-loop re-simulation of one logged trial: the SITL started from the logged state, with
the same autopilot set-up and the same onboard code (``crp onboard``'s core, in this process),
producing a log of the same messages (:class:`sitl.gap.flightlog.TrialLog`).

The re-simulation starts ``before_contact`` seconds before the logged first contact (or at the
log's start if that is later), from the motion-capture position and velocity, the attitude
estimate and its rates there. Its times are shifted to the real log's clock, so that both logs
can be compared sample by sample. Results are memoized by their inputs (:class:`Cache`).
"""

from __future__ import annotations

import functools
import hashlib
import math
import pickle
from dataclasses import dataclass, replace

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
    # the IMU noise flown, factors on the vehicle file's σ (accelerometer, gyroscope): the
    # levels the logs measured (sitl.gap.noise); (1, 1) the file's
    noise_scale: tuple[float, float] = (1.0, 1.0)

    def __getstate__(self) -> dict:
        # the file's noise leaves the state (and so every cache key) as it was before the
        # field existed: stored re-simulations stay valid
        state = dict(self.__dict__)
        if state.get("noise_scale") == (1.0, 1.0):
            del state["noise_scale"]
        return state

    def __setstate__(self, state: dict) -> None:
        for k, v in {"noise_scale": (1.0, 1.0), **state}.items():
            object.__setattr__(self, k, v)

    def key(self, chosen, noise_seed) -> str:
        # without sensor noise the noise level flies nothing: one key for every level
        setup = self if noise_seed is not None else replace(self, noise_scale=(1.0, 1.0))
        blob = pickle.dumps(
            (setup, tuple((n, tuple(sorted(v.items()))) for n, v in chosen), noise_seed)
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
    from sitl.gap.model import with_noise
    from sitl.server.sitl_scenario import SitlScenario
    from sitl.simulator import Wall
    from sitl.studies.flight import fly
    from sitl.vehicle import load_vehicle

    if setup.vehicle not in _VEHICLES:
        _VEHICLES[setup.vehicle] = load_vehicle(setup.vehicle)
    wall = Wall.through(setup.wall_point, setup.wall_normal)
    vehicle = with_noise(_VEHICLES[setup.vehicle], *setup.noise_scale)
    change = apply(Context(vehicle, (wall,)), list(chosen))
    state = {
        "position": setup.position,
        "velocity": setup.velocity,
        "quaternion": setup.quaternion,
        "rates": setup.rates,
        "altitude": setup.altitude,
    }
    error = None
    if noise_seed is not None:
        # the logged state is an estimate: a noise replica's truth is a draw within the
        # estimate's accuracy of it, and its estimator starts on the logged state, as the
        # log's own was (a real vehicle's, or a synthetic log's: see sitl.gap.synthetic)
        error = start_error(noise_seed)
        state = dict(state)
        state["position"] = tuple(np.subtract(state["position"], error[0]))
        state["velocity"] = tuple(np.subtract(state["velocity"], error[1]))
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
        # the autopilot flies on its estimate, as a real one does: with sensor noise, so that
        # noise changes the trajectory (the noise band is the closed loop's), and without, so
        # that an effect on the IMU (a latency, a filter, a scale factor) reaches the loop
        estimate=True,
        estimate_error=error,
        params=params,
        vehicle=change.vehicle,
        effects=change.effects,
        messages=messages,
        tlog=tlog,
    )
    log = from_messages(setup.name, messages)
    return _shifted(log, setup.t0)


@functools.cache
def _settled_estimator():
    """The autopilot's estimator as the SITL builds it, for its settled error (built once)."""
    from sitl.sensors.estimator import Estimator, load_estimator_params
    from sitl.server.server import DT

    return Estimator(load_estimator_params(), 9.80665, DT)


def start_error(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(m, m/s NED): an estimate's error (estimate − truth) in position and velocity at a
    flight's start, a draw of ``sitl.sensors.estimator``'s settled error (σ ≈ 0.8 mm and
    2.4 cm/s per axis) from its own stream of ``seed``. Without it, the replicas would all
    share the logged start, and every log's own estimate error at the start (a few cm/s,
    metres of flight later a few cm) would read as a systematic gap."""
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(2)[1])
    return _settled_estimator().steady_error(rng)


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
