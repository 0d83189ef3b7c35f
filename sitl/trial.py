"""The trial runner of Chapter 3: one collision simulated with the attitude hold, recorded and
summarized (first contact, δ_init, peak normal force, first-contact duration, ‖ω_xy‖ peak, category,
crash; §3.4).

The scenario (ζ, Ẋ_C, ψ and the start state) is :mod:`sitl.scenario`; this module flies it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sitl.classify import classify, first_peak, inclination_many
from sitl.control.autopilot import Autopilot, Setpoint
from sitl.control.gains import ControllerParams, load_controllers
from sitl.effects import Effect, RotorShutoffOnContact
from sitl.physics.model import N_STATE, ROTOR, P, Q, V, W
from sitl.rotations import euler_from_quat_many, quat_rotate_many
from sitl.scenario import CollisionScenario, start_state
from sitl.sensors.imu import Imu
from sitl.simulator import IntegratorSettings, Simulator, Wall
from sitl.vehicle import Vehicle

CRASH_WINDOW = 0.9  # s after first contact (§3.4)
CLASSIFY_WINDOW = 0.5  # s after first contact, see sitl.classify


@dataclass
class TrialResult:
    """Recorded response of one trial. Time series at the record rate; NED/FRD, SI."""

    scenario: CollisionScenario
    vehicle: str
    t: np.ndarray
    position: np.ndarray  # (N, 3)
    velocity: np.ndarray  # (N, 3) NED
    quaternion: np.ndarray  # (N, 4) body FRD → NED
    euler: np.ndarray  # (N, 3) roll, pitch, yaw (rad)
    rates: np.ndarray  # (N, 3) FRD (rad/s)
    zeta: np.ndarray  # (N,) rad
    rotor_speeds: np.ndarray  # (N, 4)
    deflection: np.ndarray  # (N, 4) δ per bumper (m, negative = clearance), nearest wall
    normal_force: np.ndarray  # (N, 4) F_n per bumper (N), summed over walls
    friction: np.ndarray  # (N, 4, 3) friction force per bumper, NED (N)
    contacts: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    integrator: dict = field(default_factory=dict)
    # IMU samples at the control rate when run_trial was given an Imu: "t" (s), "accel"
    # (m/s², FRD), "gyro" (rad/s, FRD), and the "seed" of its random draws
    imu: dict | None = None


def run_trial(
    vehicle: Vehicle,
    sc: CollisionScenario,
    controllers: ControllerParams | None = None,
    record_dt: float = 0.005,
    effects: list[Effect] | tuple = (),
    settings: IntegratorSettings | None = None,
    imu: Imu | None = None,
    imu_warmup: int = 0,
) -> TrialResult:
    """Simulate one collision and measure its response (see module docstring).

    With ``imu``, the IMU is sampled at every control period (200 Hz) and kept in
    ``result.imu`` with its seed; ``imu_warmup`` samples of the starting state (one noise draw
    each) come first, in ``result.imu["warmup_accel"]``/``["warmup_gyro"]`` (for a detector to
    observe before the record, as on a vehicle flying up to the start).
    """
    ctl = controllers or load_controllers()
    if sc.friction is not None:
        vehicle = vehicle.with_friction(sc.friction)
    effects = list(effects)
    if sc.rotor_shutoff is not None:
        effects.append(RotorShutoffOnContact(sc.rotor_shutoff))
    wall = Wall.thesis(sc.wall_distance)
    sim = Simulator(vehicle, [wall], effects, settings or IntegratorSettings())
    pilot = Autopilot(sim, ctl)
    height = ctl.altitude_setpoint
    position, velocity, q = start_state(sim, sc, height)
    sim.reset(position=position, velocity_ned=velocity, quaternion=q)
    roll, pitch, yaw = sc.attitude()
    pilot.setpoint = Setpoint(mode="attitude", roll=roll, pitch=pitch, yaw_rate=0.0)
    # Start trimmed: rotor speeds as the controller would command them at t = 0.
    cmd = pilot.update()
    sim.reset(position=position, velocity_ned=velocity, quaternion=q, rotor_speeds=cmd)

    warm = [imu.sample(sim) for _ in range(imu_warmup)] if imu is not None else []
    control_dt = 1.0 / ctl.rate
    per_control = max(1, round(control_dt / record_dt))
    record_dt = control_dt / per_control
    n = round(sc.duration / record_dt) + 1
    times = np.zeros(n)
    states = np.zeros((n, N_STATE))
    contact_rec = np.zeros((n, 4, 1, 6))
    imu_rec: list = []
    e_n = np.asarray(wall.normal)
    switched = False
    crash_time = math.nan
    last = n - 1
    for i in range(n):
        times[i] = sim.t
        states[i] = sim.y
        sim.contact_state(out=contact_rec[i])
        first = sim.contacts[0].t_start if sim.contacts else math.nan
        if not math.isnan(first) and sim.state.position[2] >= 0.0 and sim.t - first <= CRASH_WINDOW:
            crash_time = sim.t
            last = i
            break
        if i == n - 1:
            break
        if i % per_control == 0:
            if imu is not None:
                imu_rec.append(imu.sample(sim))
            if sc.after_contact == "position" and sim.contacts and not switched:
                switched = True
                target = sim.state.position - sc.target_depth * e_n
                pilot.setpoint = Setpoint(mode="position", position=target, yaw=yaw)
            cmd = pilot.update()
        sim.step(record_dt, cmd)
    rec = _series(times[: last + 1], states[: last + 1], contact_rec[: last + 1], e_n)
    result = TrialResult(scenario=sc, vehicle=vehicle.name, contacts=list(sim.contacts), **rec)
    start, end, _ = first_contact_period(sim.contacts)
    peak_total = sim.peak_total_normal_force(start, end if not math.isnan(end) else math.inf)
    result.summary = summarize(result, vehicle, crash_time, peak_total)
    result.integrator = sim.integrator_stats
    if imu is not None:
        result.imu = {
            "t": np.array([x.t for x in imu_rec]),
            "accel": np.array([x.accel for x in imu_rec]).reshape(-1, 3),
            "gyro": np.array([x.gyro for x in imu_rec]).reshape(-1, 3),
            "seed": imu.seed,
            "noise": imu.noise,
            "warmup_accel": np.array([x.accel for x in warm]).reshape(-1, 3),
            "warmup_gyro": np.array([x.gyro for x in warm]).reshape(-1, 3),
        }
    return result


def _series(t, states, contacts, e_n) -> dict:
    """The recorded state vectors and contact outputs as the named series of TrialResult."""
    q = states[:, Q]
    return {
        "t": t,
        "position": states[:, P].copy(),
        "velocity": quat_rotate_many(q, states[:, V]),
        "quaternion": q.copy(),
        "euler": euler_from_quat_many(q),
        "rates": states[:, W].copy(),
        "zeta": inclination_many(q, e_n),
        "rotor_speeds": states[:, ROTOR].copy(),
        "deflection": contacts[:, :, :, 0].max(axis=2),
        "normal_force": contacts[:, :, :, 2].sum(axis=2),
        "friction": contacts[:, :, :, 3:6].sum(axis=2),
    }


def _first_time(t: np.ndarray, flags: np.ndarray) -> float:
    hits = np.flatnonzero(flags)
    return float(t[hits[0]]) if hits.size else math.nan


def first_contact_period(contacts) -> tuple[float, float, list]:
    """Start, end (s) and members of the first contact: the first onset and every contact that
    overlaps it, so that the two bumpers of a ψ = 0 impact count as one contact."""
    if not contacts:
        return math.nan, math.nan, []
    ordered = sorted(contacts, key=lambda c: c.t_start)
    start = ordered[0].t_start
    end = ordered[0].t_end
    members = [ordered[0]]
    for c in ordered[1:]:
        if math.isnan(end) or c.t_start <= end:
            members.append(c)
            end = math.nan if math.isnan(c.t_end) or math.isnan(end) else max(end, c.t_end)
        else:
            break
    return start, end, members


def summarize(r: TrialResult, vehicle: Vehicle, crash_time: float, peak_total: float) -> dict:
    """The per-trial figures of Chapter 3 (δ_init, ‖ω_xy‖ peak, category, crash)."""
    sc = r.scenario
    start, end, members = first_contact_period(r.contacts)
    s = {
        "vehicle": vehicle.name,
        "psi_deg": sc.psi_deg,
        "speed": sc.speed,
        "zeta_deg": sc.zeta_deg,
        "friction": vehicle.mu_c,
        "collided": bool(r.contacts),
        "first_contact_time": start,
    }
    if not r.contacts:
        return s | {"category": "none", "crash": False}
    i0 = int(np.searchsorted(r.t, start))
    after = slice(i0, None)
    w_xy = np.hypot(r.rates[:, 0], r.rates[:, 1])
    t_after = r.t[after]
    k, w_peak = first_peak(t_after, w_xy[after])
    in_window = t_after <= start + CLASSIFY_WINDOW
    zeta_after = r.zeta[after][in_window]
    delta_init = max(c.peak_deflection for c in members)
    s.update(
        {
            "zeta_at_contact_deg": math.degrees(float(np.interp(start, r.t, r.zeta))),
            # Ẋ_C: the CM velocity towards the wall (along −e_N, +X for the thesis's wall)
            "speed_at_contact": float(np.interp(start, r.t, r.velocity[:, 0])),
            "first_contact_bumpers": "".join(str(c.bumper + 1) for c in members),
            "first_contact_duration": end - start,
            "delta_init": delta_init,
            "delta_init_pct_diameter": 100.0 * delta_init / (2.0 * vehicle.bumper_radius),
            "peak_normal_force_bumper": max(c.peak_normal_force for c in members),
            "peak_normal_force_total": peak_total,
            "omega_xy_peak": w_peak,
            "omega_xy_peak_time": (float(t_after[k]) - start) if k is not None else math.nan,
            # which way the first contact turned the vehicle: ζ at the ‖ω_xy‖ peak less ζ at
            # contact (> 0: toward the wall)
            "flip_deg": (
                math.degrees(float(r.zeta[after][k] - np.interp(start, r.t, r.zeta)))
                if k is not None
                else math.nan
            ),
            "zeta_min_deg": math.degrees(float(zeta_after.min())),
            "zeta_max_deg": math.degrees(float(zeta_after.max())),
            "category": classify(zeta_after),
            "n_contacts": len(r.contacts),
            "crash": not math.isnan(crash_time),
            # first time the CM reaches the ground, inside the crash window or not (there is no
            # ground in the model: the vehicle falls on through Z = 0)
            "ground_time": _first_time(r.t[after], r.position[after, 2] >= 0.0) - start,
            "crash_time": crash_time - start if not math.isnan(crash_time) else math.nan,
            "crash_distance": (
                abs(Wall.thesis(sc.wall_distance).clearance(r.position[-1]))
                if not math.isnan(crash_time)
                else math.nan
            ),
        }
    )
    return s
