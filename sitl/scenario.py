"""Collision scenarios of §3.1.3: the initial conditions and the start state they give.

A scenario is set by the inclination ζ, the incoming speed Ẋ_C and the heading ψ relative to the
wall. The vehicle starts at the altitude setpoint with its thrust axis tilted by ζ in the vertical
plane normal to the wall (no tilt along the wall), yawed by ψ from the wall normal, moving
straight at the wall, with its nearest bumper ``gap`` from the wall; the start speed is chosen so
that the CM reaches the wall at Ẋ_C despite the horizontal thrust over that gap. The attitude
controller then holds that attitude and the altitude, unaware of the collision (§3.1.2); the
trial runner that flies and records a scenario is :mod:`sitl.trial`.

For the Navi reconstructions (§4.2.3) the controller can switch, at first contact, to the
Mellinger–Kumar position controller with the target inside the wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.paramfile import Field, load_toml, resolve
from sitl.rotations import quat_from_euler
from sitl.simulator import Simulator
from sitl.vehicle import GRAVITY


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
    # True: a real approach (the Monte Carlo's start): ``speed`` is the speed at the start,
    # ``gap`` out, and the held tilt accelerates the vehicle (toward, away, sideways) on the way
    # in, so it may meet the wall faster, slower, drifting along it, or never; False: Chapter 3's
    # start, the speed corrected so that the CM meets the wall at Ẋ_C (§3.1.3)
    approach: bool = False
    # How a ζ at ψ ≠ 0 is flown (§3.1.3 states θ = −ζ, φ = 0). "pitch": as stated, at every
    # heading (the approach is pitched by ζ about the body y axis; (3.1)'s inclination of that
    # attitude is then atan(cos ψ tan ζ)); "normal_plane": the thrust tilted by ζ in the vertical
    # plane normal to the wall, so that (3.1) gives ζ itself. See README, "Scenario start".
    tilt_reading: str = "pitch"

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
        if self.tilt_reading not in ("pitch", "normal_plane"):
            problems.append(f"tilt_reading {self.tilt_reading!r} must be 'pitch' or 'normal_plane'")
        if problems:
            raise ValueError("invalid scenario: " + "; ".join(problems))

    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in rad of inclination ζ at heading ψ.

        ``tilt_reading = "pitch"`` (the default): §3.1.3's θ = −ζ, φ = 0 at every heading. The
        body z axis in NED is then ``(cos ψ sin θ, sin ψ sin θ, cos θ)``, whose projection on the
        wall-normal vertical plane has (3.1)'s inclination atan(cos ψ tan ζ) (ζ itself at ψ = 0).
        ``"normal_plane"``: ``b3 = (−sin ζ, 0, cos ζ)`` rotated by −ψ about the vertical, i.e.
        ``φ = −asin(sin ψ sin ζ)``, ``θ = atan2(−cos ψ sin ζ, cos ζ)``. Both give θ = −ζ, φ = 0
        for ψ = 0, as §3.1.3 states.
        """
        if self.roll_deg is not None and self.pitch_deg is not None:
            return (math.radians(self.roll_deg), math.radians(self.pitch_deg),
                    math.radians(self.psi_deg))  # fmt: skip
        z, p = math.radians(self.zeta_deg), math.radians(self.psi_deg)
        if self.tilt_reading == "pitch":
            return 0.0, -z, p
        roll = -math.asin(math.sin(p) * math.sin(z))
        pitch = math.atan2(-math.cos(p) * math.sin(z), math.cos(z))
        return roll, pitch, p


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
    if sc.approach:
        return position, -sc.speed * e_n, q
    # Horizontal thrust over the gap: hover thrust tilted by ζ gives g·tan ζ towards the wall.
    a_wall = GRAVITY * math.tan(math.radians(sc.zeta_deg))
    v0 = math.sqrt(max(sc.speed**2 - 2.0 * a_wall * sc.gap, 0.01 * sc.speed**2))
    return position, -v0 * e_n, q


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
    "tilt_reading": Field("str", choices=("pitch", "normal_plane"), optional=True, default="pitch"),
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
        tilt_reading=d["tilt_reading"],
    )
    return d["vehicle"], sc, d["description"]
