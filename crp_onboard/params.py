"""Pipeline parameters: dataclasses with the thesis's values as defaults, and their loader.

``params/pipeline.toml`` holds them (sections ``identification``, ``characterization``,
``reorientation``, ``vehicle`` and ``fuzzy``). Loading checks every key: an unknown key, a wrong
type or a value out of range raises :class:`PipelineParamError` naming the file, the key, the
value and what is allowed, and nothing is loaded. (The simulator has its own, richer validator;
the flight code keeps to the standard library and numpy.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10 (an ODROID's Ubuntu 22.04): the same parser, from PyPI
    import tomli as tomllib

# params/pipeline.toml, shipped inside the package (a link in the source tree, a file in the
# wheel) so that an installed companion computer finds it without a checkout
DEFAULT_FILE = Path(__file__).with_name("pipeline.toml")


# Q_acc of §5.2, (m/s²)²: Navi's free-flight accelerometer noise (10 Hz high-passed), FRD
Q_ACC = np.array([[1.33, 1.92, 0.11], [1.92, 5.94, 0.76], [0.11, 0.76, 1.28]])


class PipelineParamError(ValueError):
    """A bad pipeline parameter file or value."""


@dataclass
class IdentificationParams:
    detector: str = "thesis"  # "thesis": (5.2) as printed; "robust": see crp_onboard.identification
    threshold_g: float = 1.0  # (5.2), g ("thesis")
    lever_arm: bool = False  # use (5.4) for the wall normal
    imu_position: np.ndarray = field(
        default_factory=lambda: np.array([0.019, 0.0081, -0.048])
    )  # r_S, m FRD from the CM (§5.5.1)
    # "robust" only (docs/detection.md):
    floor_g: float = 0.9  # g: the least horizontal change from the recent mean that detects
    noise_sigmas: float = 5.5  # the change must also exceed this many σ of the measured noise
    mean_time_constant: float = 0.1  # s: the recent mean the change is taken from
    noise_time_constant: float = 2.0  # s: the running noise covariance
    noise_prior: np.ndarray = field(default_factory=lambda: Q_ACC.copy())  # (m/s²)², FRD: the
    # covariance before any sample is measured
    prior_samples: int = 20  # samples the prior weighs while the running covariance starts
    noise_floor: float = 0.3  # m/s²: least noise σ per horizontal axis (a perfect sensor)
    vertical_ratio: float = 0.6  # a change more vertical than this × horizontal is not a wall
    max_tilt: float = math.radians(60.0)  # rad: beyond it a flip or crash is under way, not a
    # collision in the pipeline's envelope (Table 5-2: |pitch| ≤ 45°, |roll| ≤ 15°)
    restart_after: float = 0.25  # s without a sample: the recent mean starts again


@dataclass
class CharacterizationParams:
    enabled: bool = True  # False: the thesis's pipeline without characterization
    q_samples_before: int = 2  # indicator 1 uses q̂ this many samples before t_D
    accel_time_us: int = 8000  # indicator 2, after t_D
    flip_time_us: int = 8000  # indicator 3, after t_D
    omega_time_us: int = 12000  # indicator 4, after t_D


@dataclass
class ReorientationParams:
    a_ref_gain: float = 0.75  # (5.9), × g
    hover_thrust: float = 0.5  # normalized; the process reads PX4's MPC_THR_HOVER at start-up
    max_thrust: float = 0.9  # normalized cap of the stage-1 thrust
    stage1_tolerance: float = 0.3  # rad, thrust axis to a_ref − g
    upright_tolerance: float = 0.3  # rad of tilt
    rate_tolerance: float = 0.5  # rad/s, roll and pitch rates
    pinned_angle: float = math.radians(40.0)  # rad: thrust axis this close to the wall's normal
    pinned_thrust: float = 0.3  # × hover thrust while pinned against the wall
    vertical_damping: float = 0.0  # 1/s: thrust × (g + k v_Z)/g during recovery (0: off)
    stale_after: float = 0.05  # s without an IMU sample that aborts a recovery
    settle_time: float = 0.0  # s the upright criteria must hold before recovery is complete
    timeout: float = 3.0  # s after t_D
    handback_mode: str = "hold"  # "hold" (PX4 Hold) or "position" (PX4 Position)
    benign_every: int = 4  # samples between benign setpoints while idle (50 Hz at 200 Hz)
    setpoint_kind: str = "attitude"  # "attitude" or "rates" (FRD body rates)
    rate_gain: float = 6.0  # 1/s, body rates per rad of attitude error ("rates" only)
    max_rate: float = 8.0  # rad/s, limit of the commanded body rate ("rates" only)
    law: str = "release"  # "release" (ours), "thesis" (§5.4 as printed), "pinned_thrust"
    arrest_rate: float = 3.0  # 1/s: pinned and still turning into the wall this fast: arrest
    contact_free_g: float = 1.0  # g: recovered also needs the horizontal â below this
    away_distance: float = 0.0  # m off the wall (IMU lower bound, crp_onboard.away): recovered
    # also needs it ("release" law; 0: off)
    away_tilt: float = 0.25  # rad: the tilt toward ê_N while short of away_distance
    away_contact_g: float = 0.5  # g: body x-y CM specific force above it is a wall contact
    away_rebound: float = 0.0  # share of the velocity gained after the contact's peak taken as
    # the velocity leaving the wall (0: none, a strict lower bound)


@dataclass
class VehicleParams:
    """Vehicle-state gating and stream health (crp_onboard.vehicle_state, .stream_health)."""

    require_armed: bool = True  # detection only while the autopilot reports armed
    require_in_air: bool = True  # detection only while MAV_LANDED_STATE_IN_AIR
    arm_delay: float = 1.0  # s armed and in the air after a watched take-off before arming
    state_timeout: float = 3.0  # s (IMU clock) without the autopilot's HEARTBEAT: state stale
    min_rate: float = 150.0  # Hz: slowest IMU and attitude stream detection accepts (5.2)
    max_attitude_age: float = 0.02  # s: an IMU sample paired with an older attitude is dropped
    ardupilot_handback: str = "prior"  # "prior" (the mode flown before), "loiter", "alt_hold"
    ardupilot_fallback: str = "loiter"  # when the prior mode is unknown or not one to return to


@dataclass
class PipelineParams:
    identification: IdentificationParams = field(default_factory=IdentificationParams)
    characterization: CharacterizationParams = field(default_factory=CharacterizationParams)
    reorientation: ReorientationParams = field(default_factory=ReorientationParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    fuzzy: dict = field(default_factory=dict)  # the Mamdani system, see crp_onboard.fuzzy
    source: str = ""


# key: (low, high) for numbers, or the allowed strings
_RANGES = {
    "threshold_g": (0.1, 20.0),
    "detector": ("thesis", "robust"),
    "floor_g": (0.1, 20.0),
    "noise_sigmas": (1.0, 50.0),
    "mean_time_constant": (0.005, 10.0),
    "noise_time_constant": (0.05, 600.0),
    "noise_prior": (-1000.0, 1000.0),
    "prior_samples": (1, 100_000),
    "noise_floor": (0.0, 100.0),
    "vertical_ratio": (0.0, 100.0),
    "max_tilt": (0.1, math.pi),
    "restart_after": (0.01, 60.0),
    "imu_position": (-1.0, 1.0),
    "q_samples_before": (0, 50),
    "accel_time_us": (1, 200_000),
    "flip_time_us": (1, 200_000),
    "omega_time_us": (1, 200_000),
    "a_ref_gain": (0.0, 2.0),
    "hover_thrust": (0.05, 0.95),
    "max_thrust": (0.1, 1.0),
    "stage1_tolerance": (0.01, 1.5),
    "upright_tolerance": (0.01, 1.5),
    "rate_tolerance": (0.01, 20.0),
    "settle_time": (0.0, 2.0),
    "stale_after": (0.006, 5.0),
    "vertical_damping": (0.0, 20.0),
    "pinned_angle": (0.0, 1.6),
    "pinned_thrust": (0.0, 1.0),
    "timeout": (0.1, 60.0),
    "handback_mode": ("hold", "position"),
    "benign_every": (1, 200),
    "setpoint_kind": ("attitude", "rates"),
    "rate_gain": (0.1, 50.0),
    "max_rate": (0.5, 40.0),
    "arm_delay": (0.0, 30.0),
    "state_timeout": (0.5, 60.0),
    "min_rate": (1.0, 1000.0),
    "max_attitude_age": (0.001, 1.0),
    "ardupilot_handback": ("prior", "loiter", "alt_hold"),
    "ardupilot_fallback": ("loiter", "alt_hold"),
    "law": ("release", "thesis", "pinned_thrust"),
    "arrest_rate": (0.0, 20.0),
    "contact_free_g": (0.1, 20.0),
    "away_distance": (0.0, 2.0),
    "away_tilt": (0.0, 0.8),
    "away_contact_g": (0.05, 5.0),
    "away_rebound": (0.0, 1.0),
}


def range_of(key: str) -> tuple:
    """The allowed range (low, high) of a parameter, or its allowed strings."""
    return _RANGES[key]


def _coerce(where: str, key: str, value, default):
    allowed = _RANGES.get(key)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise PipelineParamError(f"{where}.{key} = {value!r}: must be true or false")
        return value
    if isinstance(default, str):
        if value not in allowed:
            raise PipelineParamError(f"{where}.{key} = {value!r}: allowed {', '.join(allowed)}")
        return value
    if isinstance(default, np.ndarray):
        arr = np.asarray(value, dtype=float) if isinstance(value, list) else None
        if arr is None or arr.shape != default.shape or not np.all(np.isfinite(arr)):
            shape = "x".join(map(str, default.shape))
            raise PipelineParamError(f"{where}.{key} = {value!r}: must be {shape} numbers")
        lo, hi = allowed
        if np.any(arr < lo) or np.any(arr > hi):
            raise PipelineParamError(f"{where}.{key} = {value!r}: each in [{lo}, {hi}]")
        return arr
    kind = int if isinstance(default, int) else float
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or (kind is int and not isinstance(value, int))
    ):
        raise PipelineParamError(f"{where}.{key} = {value!r}: must be {kind.__name__}")
    lo, hi = allowed
    if not (math.isfinite(value) and lo <= value <= hi):
        raise PipelineParamError(f"{where}.{key} = {value!r}: allowed [{lo}, {hi}]")
    return kind(value)


def _section(where: str, cls, data: dict):
    obj = cls()
    names = {f.name for f in fields(cls)}
    for key, value in data.items():
        if key not in names:
            raise PipelineParamError(
                f"{where}: unknown key {key!r}; allowed: {', '.join(sorted(names))}"
            )
        setattr(obj, key, _coerce(where, key, value, getattr(obj, key)))
    return obj


def params_from_dict(data: dict, source: str = "<dict>") -> PipelineParams:
    """Validated :class:`PipelineParams` from a dict laid out like params/pipeline.toml."""
    sections = {
        "identification": IdentificationParams,
        "characterization": CharacterizationParams,
        "reorientation": ReorientationParams,
        "vehicle": VehicleParams,
    }
    unknown = set(data) - set(sections) - {"fuzzy", "description"}
    if unknown:
        raise PipelineParamError(f"{source}: unknown section(s) {sorted(unknown)}")
    out = PipelineParams(source=source)
    for name, cls in sections.items():
        setattr(out, name, _section(f"{source}: [{name}]", cls, data.get(name, {})))
    q = out.identification.noise_prior
    if not np.allclose(q, q.T) or np.linalg.eigvalsh(q).min() < 0.0:
        raise PipelineParamError(
            f"{source}: [identification].noise_prior = {q.tolist()}: must be a covariance "
            "(symmetric, no negative eigenvalue)"
        )
    if "fuzzy" not in data:
        raise PipelineParamError(f"{source}: missing section [fuzzy] (the Mamdani system)")
    out.fuzzy = data["fuzzy"]
    return out


def load_params(path: str | Path | None = None) -> PipelineParams:
    """Load and validate a pipeline parameter file (default: params/pipeline.toml)."""
    p = Path(path) if path is not None else DEFAULT_FILE
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise PipelineParamError(f"{p}: no such pipeline parameter file") from None
    except tomllib.TOMLDecodeError as exc:
        raise PipelineParamError(f"{p}: not valid TOML: {exc}") from None
    return params_from_dict(data, str(p))
