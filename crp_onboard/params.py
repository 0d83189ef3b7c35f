"""Pipeline parameters: dataclasses with the thesis's values as defaults, and their loader.

``params/pipeline.toml`` holds them (sections ``identification``, ``characterization``,
``reorientation``, ``handback``, ``vehicle`` and ``fuzzy``). Loading checks every key: an
unknown key, a wrong type or a value out of range raises :class:`PipelineParamError` naming the
file, the key, the value and what is allowed (every problem of the file at once), and nothing is
loaded. The validator is ``crp_onboard.paramspec``, the one the simulator's files use too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from crp_onboard.paramspec import Field, ParamError, read_toml, validate

# params/pipeline.toml, shipped inside the package (a link in the source tree, a file in the
# wheel) so that an installed companion computer finds it without a checkout
DEFAULT_FILE = Path(__file__).with_name("pipeline.toml")


# Q_acc of §5.2, (m/s²)²: Navi's free-flight accelerometer noise (10 Hz high-passed), FRD
Q_ACC = np.array([[1.33, 1.92, 0.11], [1.92, 5.94, 0.76], [0.11, 0.76, 1.28]])


class PipelineParamError(ParamError):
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
class HandbackParams:
    """The hand-back after a recovery (crp_onboard.handback): where the autopilot takes over."""

    hold_distance: float = 0.15  # m off the contact point along ê_N (0: hand back where it is)
    reach: float = 0.32  # m, the bumpers' largest horizontal extent from the CM, level
    reach_min: float = 0.26  # m, and their smallest (along a body axis): the margin's bounds
    policy: str = "hold"  # after the hand-back: "hold", "land", "rtl" or "resume" (the mode
    # flown before the collision, a mission included)
    approach_speed: float = 0.5  # m/s: the reference's speed toward the hold point (PX4)
    approach_accel: float = 3.0  # m/s²: and its acceleration (0.3 g: below the detector's floor)
    arrive_tolerance: float = 0.05  # m from the hold point: arrived
    arrive_speed: float = 0.2  # m/s: and slower than this
    handback_timeout: float = 5.0  # s flying to the hold point before handing back anyway
    position_timeout: float = 0.2  # s: a LOCAL_POSITION_NED older than this is not valid
    fallback_tilt: float = 0.25  # rad toward ê_N while short of hold_distance (IMU-only)
    fallback_timeout: float = 1.5  # s of the IMU-only fallback before handing back anyway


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
    handback: HandbackParams = field(default_factory=HandbackParams)
    fuzzy: dict = field(default_factory=dict)  # the Mamdani system, see crp_onboard.fuzzy
    source: str = ""


def _num(low: float, high: float, unit: str = "", kind: str = "float") -> Field:
    return Field(kind, low=low, high=high, unit=unit)


def _int(low: int, high: int, unit: str = "") -> Field:
    return Field("int", low=low, high=high, unit=unit)


def _one_of(*choices: str) -> Field:
    return Field("str", choices=choices)


# Every key's kind, range and unit (what each means: the dataclasses above)
SPEC: dict[str, Field] = {
    "detector": _one_of("thesis", "robust"),
    "threshold_g": _num(0.1, 20.0, "g"),
    "lever_arm": Field("bool"),
    "imu_position": Field("array", shape=(3,), low=-1.0, high=1.0, unit="m"),
    "floor_g": _num(0.1, 20.0, "g"),
    "noise_sigmas": _num(1.0, 50.0),
    "mean_time_constant": _num(0.005, 10.0, "s"),
    "noise_time_constant": _num(0.05, 600.0, "s"),
    "noise_prior": Field("array", shape=(3, 3), low=-1000.0, high=1000.0, unit="(m/s²)²"),
    "prior_samples": _int(1, 100_000, "samples"),
    "noise_floor": _num(0.0, 100.0, "m/s²"),
    "vertical_ratio": _num(0.0, 100.0),
    "max_tilt": _num(0.1, math.pi, "rad"),
    "restart_after": _num(0.01, 60.0, "s"),
    "enabled": Field("bool"),
    "q_samples_before": _int(0, 50, "samples"),
    "accel_time_us": _int(1, 200_000, "µs"),
    "flip_time_us": _int(1, 200_000, "µs"),
    "omega_time_us": _int(1, 200_000, "µs"),
    "a_ref_gain": _num(0.0, 2.0, "g"),
    "hover_thrust": _num(0.05, 0.95, "normalized"),
    "max_thrust": _num(0.1, 1.0, "normalized"),
    "stage1_tolerance": _num(0.01, 1.5, "rad"),
    "upright_tolerance": _num(0.01, 1.5, "rad"),
    "rate_tolerance": _num(0.01, 20.0, "rad/s"),
    "pinned_angle": _num(0.0, 1.6, "rad"),
    "pinned_thrust": _num(0.0, 1.0, "× hover thrust"),
    "vertical_damping": _num(0.0, 20.0, "1/s"),
    "stale_after": _num(0.006, 5.0, "s"),
    "settle_time": _num(0.0, 2.0, "s"),
    "timeout": _num(0.1, 60.0, "s"),
    "handback_mode": _one_of("hold", "position"),
    "benign_every": _int(1, 200, "samples"),
    "setpoint_kind": _one_of("attitude", "rates"),
    "rate_gain": _num(0.1, 50.0, "1/s"),
    "max_rate": _num(0.5, 40.0, "rad/s"),
    "law": _one_of("release", "thesis", "pinned_thrust"),
    "arrest_rate": _num(0.0, 20.0, "1/s"),
    "contact_free_g": _num(0.1, 20.0, "g"),
    "away_distance": _num(0.0, 2.0, "m"),
    "away_tilt": _num(0.0, 0.8, "rad"),
    "away_contact_g": _num(0.05, 5.0, "g"),
    "away_rebound": _num(0.0, 1.0),
    "hold_distance": _num(0.0, 5.0, "m"),
    "reach": _num(0.0, 3.0, "m"),
    "reach_min": _num(0.0, 3.0, "m"),
    "policy": _one_of("hold", "land", "rtl", "resume"),
    "approach_speed": _num(0.05, 5.0, "m/s"),
    "approach_accel": _num(0.1, 10.0, "m/s²"),
    "arrive_tolerance": _num(0.01, 2.0, "m"),
    "arrive_speed": _num(0.01, 5.0, "m/s"),
    "handback_timeout": _num(0.5, 120.0, "s"),
    "position_timeout": _num(0.01, 5.0, "s"),
    "fallback_tilt": _num(0.0, 0.5, "rad"),
    "fallback_timeout": _num(0.1, 10.0, "s"),
    "require_armed": Field("bool"),
    "require_in_air": Field("bool"),
    "arm_delay": _num(0.0, 30.0, "s"),
    "state_timeout": _num(0.5, 60.0, "s"),
    "min_rate": _num(1.0, 1000.0, "Hz"),
    "max_attitude_age": _num(0.001, 1.0, "s"),
    "ardupilot_handback": _one_of("prior", "loiter", "alt_hold"),
    "ardupilot_fallback": _one_of("loiter", "alt_hold"),
}
_SECTIONS = {
    "identification": IdentificationParams,
    "characterization": CharacterizationParams,
    "reorientation": ReorientationParams,
    "vehicle": VehicleParams,
    "handback": HandbackParams,
}


def range_of(key: str) -> tuple:
    """The allowed range (low, high) of a parameter, or its allowed strings."""
    f = SPEC[key]
    return f.choices if f.choices else (f.low, f.high)


def _schema(cls) -> dict[str, Field]:
    """The section's schema: every field optional, defaulting to the dataclass's value."""
    defaults = cls()
    return {f.name: replace(SPEC[f.name], optional=True, default=getattr(defaults, f.name))
            for f in fields(cls)}  # fmt: skip


def params_from_dict(data: dict, source: str = "<dict>") -> PipelineParams:
    """Validated :class:`PipelineParams` from a dict laid out like params/pipeline.toml."""
    problems: list[str] = []
    unknown = set(data) - set(_SECTIONS) - {"fuzzy", "description"}
    if unknown:
        allowed = ", ".join([*_SECTIONS, "fuzzy", "description"])
        problems.append(f"{source}: unknown section(s) {sorted(unknown)} (allowed: {allowed})")
    if "fuzzy" not in data:
        problems.append(f"{source}: missing section [fuzzy] (the Mamdani system)")
    out = PipelineParams(source=source)
    for name, cls in _SECTIONS.items():
        values, found = validate(data.get(name, {}), _schema(cls), source, name + ".")
        problems += found
        if not found:
            setattr(out, name, cls(**values))
    if problems:
        raise PipelineParamError("\n".join(problems))
    q = out.identification.noise_prior
    if not np.allclose(q, q.T) or np.linalg.eigvalsh(q).min() < 0.0:
        raise PipelineParamError(
            f"{source}: [identification].noise_prior = {q.tolist()}: must be a covariance "
            "(symmetric, no negative eigenvalue)"
        )
    out.fuzzy = data["fuzzy"]
    return out


def load_params(path: str | Path | None = None) -> PipelineParams:
    """Load and validate a pipeline parameter file (default: params/pipeline.toml)."""
    p = Path(path) if path is not None else DEFAULT_FILE
    try:
        data = read_toml(p, "pipeline parameter file")
    except ParamError as exc:
        raise PipelineParamError(str(exc)) from None
    return params_from_dict(data, str(p))
