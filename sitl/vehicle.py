"""Vehicle parameters (params/vehicles/*.toml): schema, validation and packing for the kernel."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sitl.paramfile import Field, ParamError, load_toml, resolve
from sitl.physics.model import ModelArrays

GRAVITY = 9.80665  # m/s², standard gravity (PX4's CONSTANTS_ONE_G)

_POS = {"low": -5.0, "high": 5.0, "unit": "m"}

SCHEMA = {
    "name": Field("str"),
    "inertia": {
        "mass": Field("float", low=0.0, low_open=True, high=100.0, unit="kg"),
        "matrix": Field("array", shape=(3, 3), low=-10.0, high=10.0, unit="kg·m²"),
    },
    "rotors": {
        "positions": Field("array", shape=(4, 3), **_POS),
        "thrust_coefficient": Field("float", low=0.0, low_open=True, unit="N/(rad/s)²"),
        "drag_coefficient": Field("float", low=0.0, unit="N·m/(rad/s)²"),
        "rotor_inertia": Field("float", low=0.0, unit="kg·m²"),
        "spin": Field("array", shape=(4,), low=-1.0, high=1.0),
        "speed_min": Field("float", low=0.0, unit="rad/s"),
        "speed_max": Field("float", low=0.0, low_open=True, high=1e5, unit="rad/s"),
        "motor_time_constant": Field("float", low=0.0, high=1.0, unit="s"),
    },
    "contact": {
        "stiffness": Field("float", low=0.0, low_open=True, unit="N/m^n"),
        "exponent": Field("float", low=0.0, low_open=True, high=3.0),
        "restitution": Field("float", low=0.0, low_open=True, high=1.0),
        "friction_coefficient": Field("float", low=0.0, high=5.0),
        "friction_threshold_speed": Field("float", low=0.0, low_open=True, unit="m/s"),
        "min_impact_speed": Field("float", low=0.0, low_open=True, unit="m/s"),
    },
    "bumpers": {
        "radius": Field("float", low=0.0, low_open=True, high=2.0, unit="m"),
        "tilt": Field("float", low=-45.0, high=45.0, unit="deg"),
        "tilt_axis": Field("str", choices=("longitudinal", "radial")),
        "centres": Field("array", shape=(4, 3), **_POS),
    },
    "imu": {
        "rate": Field("float", low=0.0, low_open=True, high=10000.0, unit="Hz"),
        "position": Field("array", shape=(3,), low=-1.0, high=1.0, unit="m"),
        "accel_covariance": Field("array", shape=(3, 3), low=-1e3, high=1e3, unit="(m/s²)²"),
        "gyro_noise_std": Field("float", low=0.0, high=10.0, unit="rad/s"),
        "gyro_bias": Field("array", shape=(3,), low=-10.0, high=10.0, unit="rad/s"),
    },
}


@dataclass(frozen=True)
class ImuParams:
    """IMU model parameters: rate (Hz), r_S (m, FRD), Q_acc ((m/s²)²), gyro noise/bias (rad/s)."""

    rate: float
    position: np.ndarray
    accel_covariance: np.ndarray
    gyro_noise_std: float
    gyro_bias: np.ndarray


@dataclass(frozen=True)
class Vehicle:
    """A validated vehicle. All fields SI; vectors FRD about the CM."""

    name: str
    mass: float
    inertia: np.ndarray
    rotor_pos: np.ndarray
    k_t: float
    k_d: float
    j_r: float
    rotor_spin: np.ndarray
    omega_min: float
    omega_max: float
    motor_tau: float
    k_contact: float
    n_contact: float
    restitution: float
    mu_c: float
    v_th: float
    v_i_min: float
    bumper_radius: float
    bumper_tilt: float  # rad
    bumper_tilt_axis: str
    bumper_centre: np.ndarray
    imu: ImuParams
    source: str = ""

    @property
    def hover_speed(self) -> float:
        """Rotor speed (rad/s) at which four rotors carry the weight."""
        return math.sqrt(self.mass * GRAVITY / (4.0 * self.k_t))

    def with_friction(self, mu_c: float) -> Vehicle:
        """The same vehicle with another Coulomb coefficient (μ_C = 0 for no friction)."""
        if not (mu_c >= 0.0 and math.isfinite(mu_c)):
            raise ParamError(f"friction coefficient must be a number >= 0, got {mu_c!r}")
        return replace(self, mu_c=float(mu_c))

    def bumper_frames(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit normal n̂_b and in-plane unit vectors û_b, ŵ_b = n̂_b × û_b of each circle (FRD).

        Untilted, a circle lies in the body xy plane with its normal up (−z). Tilted by τ
        "towards the body centre", the normal leans by τ towards the centre, which raises the
        circle's outer edge (see params/vehicles/navi.toml for the two readings).
        """
        up = np.array([0.0, 0.0, -1.0])
        normals, us, ws = [], [], []
        for c in self.bumper_centre:
            if self.bumper_tilt_axis == "longitudinal":
                outward = np.array([math.copysign(1.0, c[0]), 0.0, 0.0])
            else:
                outward = np.array([c[0], c[1], 0.0]) / math.hypot(c[0], c[1])
            n = math.cos(self.bumper_tilt) * up - math.sin(self.bumper_tilt) * outward
            n /= np.linalg.norm(n)
            x = np.array([1.0, 0.0, 0.0])
            u = x - (x @ n) * n
            u /= np.linalg.norm(u)
            normals.append(n)
            us.append(u)
            ws.append(np.cross(n, u))
        return np.array(normals), np.array(us), np.array(ws)

    def model_arrays(self) -> ModelArrays:
        """Pack for the compiled kernel."""
        _, u, w = self.bumper_frames()
        e = self.restitution
        return ModelArrays(
            mass=self.mass,
            inertia=np.ascontiguousarray(self.inertia),
            inertia_inv=np.ascontiguousarray(np.linalg.inv(self.inertia)),
            gravity=GRAVITY,
            rotor_pos=np.ascontiguousarray(self.rotor_pos),
            rotor_spin=np.ascontiguousarray(self.rotor_spin),
            k_t=self.k_t,
            k_d=self.k_d,
            j_r=self.j_r,
            omega_min=self.omega_min,
            omega_max=self.omega_max,
            motor_tau=self.motor_tau,
            bumper_centre=np.ascontiguousarray(self.bumper_centre),
            bumper_u=np.ascontiguousarray(u),
            bumper_w=np.ascontiguousarray(w),
            bumper_radius=self.bumper_radius,
            k_contact=self.k_contact,
            n_contact=self.n_contact,
            hm_factor=6.0 * (1.0 - e) / ((2.0 * e - 1.0) ** 2 + 3.0),  # (2.11)
            mu_c=self.mu_c,
            v_th=self.v_th,
            v_i_min=self.v_i_min,
        )


def _check_positive_definite(name: str, m: np.ndarray, where: str, problems: list[str]) -> None:
    if not np.allclose(m, m.T, rtol=0.0, atol=1e-12 * max(1.0, float(np.abs(m).max()))):
        problems.append(f"{where}: '{name}' is not symmetric")
        return
    eig = np.linalg.eigvalsh(m)
    if eig.min() <= 0.0:
        problems.append(
            f"{where}: '{name}' is not positive definite (eigenvalues {np.array2string(eig)})"
        )


def load_vehicle(name_or_path: str | Path) -> Vehicle:
    """Load and validate a vehicle by preset name (``navi``, ``spiri``) or TOML path.

    Raises:
        ParamError: naming the file and every key that is missing, mistyped or out of range,
            or a non-positive-definite inertia or accelerometer covariance.
    """
    path = resolve(str(name_or_path), "vehicles")
    d = load_toml(path, SCHEMA)
    where = str(path)
    problems: list[str] = []
    _check_positive_definite("inertia.matrix", d["inertia"]["matrix"], where, problems)
    _check_positive_definite("imu.accel_covariance", d["imu"]["accel_covariance"], where, problems)
    r = d["rotors"]
    if r["speed_min"] >= r["speed_max"]:
        problems.append(f"{where}: 'rotors.speed_min' must be below 'rotors.speed_max'")
    if not all(abs(abs(s) - 1.0) < 1e-12 for s in r["spin"]):
        problems.append(f"{where}: 'rotors.spin' must hold only +1 or -1, got {r['spin']}")
    if problems:
        raise ParamError("\n".join(problems))
    c, b, i = d["contact"], d["bumpers"], d["imu"]
    return Vehicle(
        name=d["name"],
        mass=d["inertia"]["mass"],
        inertia=d["inertia"]["matrix"],
        rotor_pos=r["positions"],
        k_t=r["thrust_coefficient"],
        k_d=r["drag_coefficient"],
        j_r=r["rotor_inertia"],
        rotor_spin=r["spin"],
        omega_min=r["speed_min"],
        omega_max=r["speed_max"],
        motor_tau=r["motor_time_constant"],
        k_contact=c["stiffness"],
        n_contact=c["exponent"],
        restitution=c["restitution"],
        mu_c=c["friction_coefficient"],
        v_th=c["friction_threshold_speed"],
        v_i_min=c["min_impact_speed"],
        bumper_radius=b["radius"],
        bumper_tilt=math.radians(b["tilt"]),
        bumper_tilt_axis=b["tilt_axis"],
        bumper_centre=b["centres"],
        imu=ImuParams(
            rate=i["rate"],
            position=i["position"],
            accel_covariance=i["accel_covariance"],
            gyro_noise_std=i["gyro_noise_std"],
            gyro_bias=i["gyro_bias"],
        ),
        source=where,
    )
