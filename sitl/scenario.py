"""Collision scenarios of §3.1.3 and the trial runner that records their response.

A scenario is set by the inclination ζ, the incoming speed Ẋ_C and the heading ψ relative to the
wall. The vehicle starts at the altitude setpoint with its thrust axis tilted by ζ in the vertical
plane normal to the wall (no tilt along the wall), yawed by ψ from the wall normal, moving
straight at the wall, with its nearest bumper ``gap`` from the wall; the start speed is chosen so
that the CM reaches the wall at Ẋ_C despite the horizontal thrust over that gap. The attitude
controller then holds that attitude and the altitude, unaware of the collision (§3.1.2).

For the Navi reconstructions (§4.2.3) the controller can switch, at first contact, to the
Mellinger–Kumar position controller with the target inside the wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sitl.autopilot import Autopilot, Setpoint
from sitl.classify import classify, first_peak, inclination_many
from sitl.control.gains import ControllerParams, load_controllers
from sitl.effects import Effect, RotorShutoffOnContact
from sitl.imu import Imu
from sitl.paramfile import Field, load_toml, resolve
from sitl.physics.model import N_STATE, ROTOR, P, Q, V, W
from sitl.rotations import euler_from_quat_many, quat_from_euler, quat_rotate_many
from sitl.simulator import IntegratorSettings, Simulator, Wall
from sitl.vehicle import GRAVITY, Vehicle

CRASH_WINDOW = 0.9  # s after first contact (§3.4)
CLASSIFY_WINDOW = 0.5  # s after first contact, see sitl.classify


@dataclass(frozen=True)
class CollisionScenario:
    """Initial collision conditions. Angles in degrees at this edge, SI otherwise."""

    zeta_deg: float
    speed: float  # Ẋ_C, m/s, towards the wall
    psi_deg: float = 0.0
    friction: float | None = None  # μ_C; None keeps the vehicle's
    wall_distance: float = 1.5  # m, the wall is the plane X = d (§3.1)
    gap: float = 1e-3  # m between the nearest bumper point and the wall at t = 0
    duration: float = 1.5  # s
    after_contact: str = "attitude"  # or "position": Mellinger–Kumar, target inside the wall
    target_depth: float = 0.5  # m into the wall of the position target (after_contact="position")
    rotor_shutoff: tuple[float, float, float, float] | None = None  # Spiri: decay constants, s
    # Table 5–2's parameterization: when both are set, the attitude is (roll, pitch, ψ) as given
    # (Z-Y-X, degrees) instead of the pure inclination ζ, which is then that attitude's ζ (3.1)
    roll_deg: float | None = None
    pitch_deg: float | None = None

    @classmethod
    def from_euler(cls, roll_deg: float, pitch_deg: float, yaw_deg: float, speed: float,
                   **kw) -> CollisionScenario:  # fmt: skip
        """A collision at Euler angles (deg; Table 5–2: roll ±15°, pitch ±45°, yaw ±45°) and
        incoming speed (m/s), against the thesis wall (normal −X)."""
        from sitl.classify import inclination
        from sitl.rotations import quat_from_euler

        q = quat_from_euler(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
        zeta = math.degrees(inclination(q, (-1.0, 0.0, 0.0)))
        return cls(zeta_deg=zeta, speed=speed, psi_deg=yaw_deg, roll_deg=roll_deg,
                   pitch_deg=pitch_deg, **kw)  # fmt: skip

    def __post_init__(self) -> None:
        problems = []
        if not -90.0 < self.zeta_deg < 90.0:
            problems.append(f"zeta {self.zeta_deg}° must be within (-90°, 90°)")
        if not 0.0 < self.speed <= 20.0:
            problems.append(f"speed {self.speed} m/s must be within (0, 20]")
        if not -180.0 <= self.psi_deg <= 180.0:
            problems.append(f"psi {self.psi_deg}° must be within [-180°, 180°]")
        if self.friction is not None and not self.friction >= 0.0:
            problems.append(f"friction {self.friction} must be >= 0")
        if self.after_contact not in ("attitude", "position"):
            problems.append(
                f"after_contact {self.after_contact!r} must be 'attitude' or 'position'"
            )
        if not 0.0 < self.duration <= 60.0:
            problems.append(f"duration {self.duration} s must be within (0, 60]")
        if not 0.0 <= self.gap <= 1.0:
            problems.append(f"gap {self.gap} m must be within [0, 1]")
        if problems:
            raise ValueError("invalid scenario: " + "; ".join(problems))

    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in rad giving inclination ζ at heading ψ, thrust tilted only in
        the vertical plane normal to the wall.

        The body z axis in NED is ``b3 = (−sin ζ, 0, cos ζ)``; rotating it by −ψ about the
        vertical gives ``(sin θ cos φ, −sin φ, cos θ cos φ)`` of the Z-Y-X Euler angles, so
        ``φ = −asin(sin ψ sin ζ)`` and ``θ = atan2(−cos ψ sin ζ, cos ζ)``. For ψ = 0 this is
        θ = −ζ, φ = 0, as §3.1.3 states.
        """
        if self.roll_deg is not None and self.pitch_deg is not None:
            return (math.radians(self.roll_deg), math.radians(self.pitch_deg),
                    math.radians(self.psi_deg))  # fmt: skip
        z, p = math.radians(self.zeta_deg), math.radians(self.psi_deg)
        roll = -math.asin(math.sin(p) * math.sin(z))
        pitch = math.atan2(-math.cos(p) * math.sin(z), math.cos(z))
        return roll, pitch, p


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


def start_state(sim: Simulator, sc: CollisionScenario, height: float):
    roll, pitch, yaw = sc.attitude()
    q = quat_from_euler(roll, pitch, yaw)
    wall = sim.walls[0]
    e_n = np.asarray(wall.normal)
    # Place the CM at the origin, find the deepest bumper point, then slide the vehicle along
    # e_N so that point sits ``gap`` in front of the wall.
    sim.reset(position=(0.0, 0.0, -height), quaternion=q)
    depth = sim.contact_state()[:, 0, 0].max()
    position = np.array([0.0, 0.0, -height]) + (depth + sc.gap) * e_n
    # Horizontal thrust over the gap: hover thrust tilted by ζ gives g·tan ζ towards the wall.
    a_wall = GRAVITY * math.tan(math.radians(sc.zeta_deg))
    v0 = math.sqrt(max(sc.speed**2 - 2.0 * a_wall * sc.gap, 0.01 * sc.speed**2))
    return position, -v0 * e_n, q


def run_trial(
    vehicle: Vehicle,
    sc: CollisionScenario,
    controllers: ControllerParams | None = None,
    record_dt: float = 0.005,
    effects: list[Effect] | tuple = (),
    settings: IntegratorSettings | None = None,
    imu: Imu | None = None,
) -> TrialResult:
    """Simulate one collision and measure its response (see module docstring).

    With ``imu``, the IMU is sampled at every control period (200 Hz) and kept in
    ``result.imu`` with its seed.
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
        if not math.isnan(first) and sim.y[2] >= 0.0 and sim.t - first <= CRASH_WINDOW:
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
                target = sim.y[0:3] - sc.target_depth * e_n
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


SCENARIO_SCHEMA = {
    "description": Field("str", optional=True, default=""),
    "vehicle": Field("str", optional=True, default="navi"),
    "zeta": Field("float", low=-89.0, high=89.0, unit="deg"),
    "speed": Field("float", low=0.0, low_open=True, high=20.0, unit="m/s"),
    "psi": Field("float", low=-180.0, high=180.0, unit="deg", optional=True, default=0.0),
    "friction": Field("float", low=0.0, high=5.0, optional=True, default=None),
    "duration": Field(
        "float", low=0.0, low_open=True, high=60.0, unit="s", optional=True, default=1.5
    ),
    "wall_distance": Field("float", low=0.5, high=100.0, unit="m", optional=True, default=1.5),
    "gap": Field("float", low=0.0, high=1.0, unit="m", optional=True, default=1e-3),
    "after_contact": Field(
        "str", choices=("attitude", "position"), optional=True, default="attitude"
    ),
    "target_depth": Field("float", low=0.0, high=10.0, unit="m", optional=True, default=0.5),
}


def load_scenario(name_or_path: str) -> tuple[str, CollisionScenario, str]:
    """A scenario preset (params/scenarios/NAME.toml) or file: (vehicle name, scenario, text)."""
    d = load_toml(resolve(name_or_path, "scenarios"), SCENARIO_SCHEMA)
    sc = CollisionScenario(
        zeta_deg=d["zeta"],
        speed=d["speed"],
        psi_deg=d["psi"],
        friction=d["friction"],
        duration=d["duration"],
        wall_distance=d["wall_distance"],
        gap=d["gap"],
        after_contact=d["after_contact"],
        target_depth=d["target_depth"],
    )
    return d["vehicle"], sc, d["description"]
