"""Pipeline parameters, declared once: each is a dataclass field carrying its default, kind,
range, unit and description, and everything else is made from that declaration.

* the validator (:data:`SPEC`, used by :func:`params_from_dict` through ``crp_onboard.paramspec``,
  the one TOML validator of crp);
* the shipped file ``params/pipeline.toml``, whose parameter sections
  ``crp_onboard.paramdoc`` writes from the declarations (the ``[fuzzy]`` system is data and
  stays as written), so its values are the defaults by construction;
* the reference ``docs/parameters.md``, written by the same tool.

To add a parameter: declare it in its section's dataclass with :func:`num`, :func:`integer`,
:func:`flag`, :func:`choice` or :func:`array`, then run ``python -m crp_onboard.paramdoc``;
``tests/test_params.py`` fails while the file or the reference is behind.

Loading checks every key: an unknown key, a wrong type or a value out of range raises
:class:`PipelineParamError` naming the file, the key, the value and what is allowed (every
problem of the file at once), and nothing is loaded. A key absent from a file takes its default.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from crp_onboard.paramspec import Field, ParamError, read_toml, validate

# params/pipeline.toml, shipped inside the package (a link in the source tree, a file in the
# wheel) so that an installed companion computer finds it without a checkout
DEFAULT_FILE = Path(__file__).with_name("pipeline.toml")


# Q_acc of §5.2, (m/s²)²: Navi's free-flight accelerometer noise (10 Hz high-passed), FRD
Q_ACC = np.array([[1.33, 1.92, 0.11], [1.92, 5.94, 0.76], [0.11, 0.76, 1.28]])


class PipelineParamError(ParamError):
    """A bad pipeline parameter file or value."""


def _declare(default: Any, spec: Field) -> Any:
    if isinstance(default, np.ndarray):
        value = default.copy()
        return field(default_factory=value.copy, metadata={"spec": spec})
    return field(default=default, metadata={"spec": spec})


def num(default: float, low: float, high: float, unit: str = "", *, doc: str,
        low_open: bool = False) -> Any:  # fmt: skip
    """A real number in [low, high] (``low_open``: (low, high]) with its unit."""
    return _declare(float(default), Field("float", low=low, high=high, low_open=low_open,
                                          unit=unit, description=doc))  # fmt: skip


def integer(default: int, low: int, high: int, unit: str = "", *, doc: str) -> Any:
    """An integer in [low, high]."""
    return _declare(int(default), Field("int", low=low, high=high, unit=unit, description=doc))


def flag(default: bool, *, doc: str) -> Any:
    """true or false."""
    return _declare(bool(default), Field("bool", description=doc))


def choice(default: str, *choices: str, doc: str) -> Any:
    """One of the named strings."""
    assert default in choices, f"{default!r} not among {choices}"
    return _declare(default, Field("str", choices=choices, description=doc))


def text(default: str, *, doc: str) -> Any:
    """A string whose form the loader checks itself (e.g. a list of flight-mode names)."""
    return _declare(str(default), Field("str", description=doc))


def array(default, shape: tuple[int, ...], low: float, high: float, unit: str = "", *,
          doc: str) -> Any:  # fmt: skip
    """An array of the given shape, every element in [low, high]."""
    value = np.array(default, dtype=float)
    assert value.shape == shape
    return _declare(value, Field("array", shape=shape, low=low, high=high, unit=unit,
                                 description=doc))  # fmt: skip


# Each declaration below reads as one block: default, range, unit, description.
# fmt: off
@dataclass
class IdentificationParams:
    """Collision identification (thesis §5.2): the collision flag t_D and the wall normal ê_N."""

    detector: str = choice(
        "robust", "thesis", "robust",
        doc="'robust' (ours, docs/detection.md): (5.2)'s spike test on the change from a 0.1 s "
        "mean, against the measured noise; 'thesis': (5.2) as printed, for the like-for-like "
        "comparison (it fires on Q_acc noise about every 33 s of hover)",
    )
    threshold_g: float = num(1.0, 0.1, 20.0, "g", doc="(5.2)'s threshold, thesis ('thesis' "
                             "detector only)")
    lever_arm: bool = flag(False, doc="use (5.4) for the wall normal (off, as the thesis flew)")
    imu_position: np.ndarray = array(
        [0.019, 0.0081, -0.048], (3,), -1.0, 1.0, "m",
        doc="r_S: the IMU's position from the CM, FRD, thesis §5.5.1",
    )
    floor_g: float = num(0.9, 0.1, 20.0, "g", doc="'robust': the least horizontal change from "
                         "the recent mean that detects (a quiet real 222 Hz PX4 hover reaches "
                         "0.70 g at a touch-and-go, at 14.5 σ of its noise; 1 g puts the "
                         "Table 5-2 median delay at 5 ms)")
    noise_sigmas: float = num(5.5, 1.0, 50.0, doc="'robust': the change must also exceed this "
                              "many σ of the measured noise (Mahalanobis; a Gaussian exceeds "
                              "5.5 σ 2.7e-7 per sample, 0.2 per hour at 200 Hz)")
    mean_time_constant: float = num(0.1, 0.005, 10.0, "s", doc="'robust': the recent mean the "
                                    "change is taken from (rejects a tilted approach's steady "
                                    "g tan ζ and attitude-estimate bias)")
    noise_time_constant: float = num(2.0, 0.05, 600.0, "s", doc="'robust': the running noise "
                                     "covariance (averages over vibration beats)")
    noise_prior: np.ndarray = array(Q_ACC, (3, 3), -1000.0, 1000.0, "(m/s²)²",
                                    doc="'robust': the covariance before any sample is "
                                    "measured, FRD: Q_acc of thesis §5.2")
    prior_samples: int = integer(20, 1, 100_000, "samples", doc="'robust': how many samples "
                                 "the prior weighs while the running covariance starts")
    noise_floor: float = num(0.3, 0.0, 100.0, "m/s²", doc="'robust': least noise σ per "
                             "horizontal axis (a perfect sensor)")
    vertical_ratio: float = num(0.6, 0.0, 100.0, doc="'robust': a change more vertical than "
                                "this × its horizontal part is a ground impact, not a wall (real "
                                "touchdowns 0.75-0.95; Table 5-2 collisions ≤ 0.45 noise-free)")
    max_tilt: float = num(1.047, 0.1, math.pi, "rad", doc="'robust': tilted beyond it (60°) "
                          "a flip or crash is under way, not a collision in the pipeline's "
                          "envelope (Table 5-2 collisions are within 47° of level at "
                          "detection)")
    restart_after: float = num(0.25, 0.01, 60.0, "s", doc="'robust': this long without a sample "
                               "and the recent mean starts again from the next one")
    impact_hold: float = num(0.5, 0.0, 10.0, "s", doc="'robust': after a ground impact (an "
                             "upward change beyond the floor, more vertical than vertical_ratio "
                             "× its horizontal part, out of the vertical noise) nothing is "
                             "detected for this long: real hard landings and crashes give "
                             "their horizontal spikes 19-81 ms after it (docs/detection.md)")


@dataclass
class CharacterizationParams:
    """Collision characterization (thesis §5.3): the four indicators and the fuzzy CRI."""

    enabled: bool = flag(True, doc="false: the thesis's pipeline without characterization")
    q_samples_before: int = integer(2, 0, 50, "samples", doc="indicator 1 uses q̂ this many "
                                    "samples before t_D, thesis §5.3.1")
    accel_time_us: int = integer(8000, 1, 200_000, "µs", doc="indicator 2 at t_D + this, "
                                 "thesis (at 200 Hz: the 10 ms sample)")
    flip_time_us: int = integer(8000, 1, 200_000, "µs", doc="indicator 3 at t_D + this, thesis")
    omega_time_us: int = integer(12000, 1, 200_000, "µs", doc="indicator 4 at t_D + this, "
                                 "thesis (at 200 Hz: the 15 ms sample)")


@dataclass
class ReorientationParams:
    """Reorientation control (thesis §5.4, (5.9)) and the end of a recovery."""

    a_ref_gain: float = num(0.75, 0.0, 2.0, "g", doc="(5.9): a_ref = a_ref_gain g CRI ê_N for "
                            "CRI ≥ 0, thesis §5.6.1")
    hover_thrust: float = num(0.5, 0.05, 0.95, "normalized", doc="hover thrust; replaced by "
                              "PX4's MPC_THR_HOVER read at start-up")
    max_thrust: float = num(0.9, 0.1, 1.0, "normalized", doc="cap of the stage-1 thrust, "
                            "leaving the attitude loop headroom")
    stage1_tolerance: float = num(0.3, 0.01, 1.5, "rad", doc="thrust axis to a_ref - g: stage 1 "
                                  "done (Dicker: 0.3 rad)")
    upright_tolerance: float = num(0.3, 0.01, 1.5, "rad", doc="tilt below which the vehicle is "
                                   "upright (Dicker's recovery simulation: 0.3 rad)")
    rate_tolerance: float = num(1.0, 0.01, 20.0, "rad/s", doc="roll and pitch rates below which "
                                "the vehicle is steady (yaw spin is no failure); Dicker's 0.5 "
                                "rad/s on every rate adds 35 ms and 0.07 m of drift "
                                "(docs/recovery.md)")
    pinned_angle: float = num(0.698, 0.0, 1.6, "rad", doc="thrust axis this close "
                              "to -ê_N (40°): pinned against the wall")
    pinned_thrust: float = num(0.3, 0.0, 1.0, "× hover thrust", doc="thrust while pinned (law "
                               "'pinned_thrust' only)")
    vertical_damping: float = num(2.0, 0.0, 20.0, "1/s", doc="thrust × (g + k v_Z)/g while "
                                  "recovering, v_Z from the IMU (ours; 0: off; not with law "
                                  "'thesis')")
    stale_after: float = num(0.05, 0.006, 5.0, "s", doc="this long without an IMU sample "
                             "mid-recovery: abort and hand back (10 samples)")
    settle_time: float = num(0.0, 0.0, 2.0, "s", doc="how long the upright criteria must hold "
                             "before the recovery is complete (contact_free_g already rules "
                             "out the impact instant; 0.05 s adds 70 ms and 0.1 m of "
                             "drift)")
    timeout: float = num(3.0, 0.1, 60.0, "s", doc="after t_D; the thesis counts a recovery not "
                         "done in 3 s as failed")
    handback_mode: str = choice("hold", "hold", "position", doc="PX4's mode of the policy "
                                "'hold' after the hand-back: 'hold' (Hold, holds position "
                                "without RC sticks) or 'position' (Position)")
    benign_every: int = integer(4, 1, 200, "samples", doc="benign setpoints every this many "
                                "samples while idle: 50 Hz at 200 Hz (PX4 needs > 2 Hz)")
    setpoint_kind: str = choice("attitude", "attitude", "rates", doc="'attitude' (PX4's "
                                "attitude loop) or 'rates' (FRD body rates)")
    rate_gain: float = num(6.0, 0.1, 50.0, "1/s", doc="body rates per rad of attitude error "
                           "('rates' only)")
    max_rate: float = num(8.0, 0.5, 40.0, "rad/s", doc="limit of the commanded body rate "
                          "('rates' only)")
    law: str = choice(
        "release", "release", "thesis", "pinned_thrust",
        doc="'release': ours, the pinned-case manoeuvre of crp_onboard/release.py; 'thesis': "
        "the two-stage law of §5.4 as printed (no pinned or vertical-damping additions); "
        "'pinned_thrust': the thesis law with a pinned thrust cut (docs/recovery.md)",
    )
    arrest_rate: float = num(3.0, 0.0, 20.0, "1/s", doc="pinned and the thrust axis still "
                             "turning into the wall faster than this (d cos/dt): arrest the "
                             "rotation first; slower: let go")
    contact_free_g: float = num(1.0, 0.1, 20.0, "g", doc="recovered also needs the horizontal "
                                "acceleration (5.1) below this: off the wall, so an upright, "
                                "slow impact is not 'recovered'")
    away_distance: float = num(0.0, 0.0, 2.0, "m", doc="> 0: recovered also needs the vehicle "
                               "this far off the wall along ê_N, a lower bound from the IMU "
                               "alone (crp_onboard/away.py; law 'release' only; 0: off)")
    away_tilt: float = num(0.25, 0.0, 0.8, "rad", doc="once upright and steady, this tilt "
                           "toward ê_N while short of away_distance (below upright_tolerance, "
                           "so the completion is not held back)")
    away_contact_g: float = num(0.5, 0.05, 5.0, "g", doc="body x-y specific force of the CM "
                                "(3-sample mean) above it is the wall (thrust is along body z "
                                "only)")
    away_rebound: float = num(0.5, 0.0, 1.0, doc="the velocity leaving the wall: this share of "
                              "what the contact gave after its peak acceleration (0: none, a "
                              "strict lower bound)")


@dataclass
class HandbackParams:
    """The hand-back after a recovery (ours, crp_onboard/handback.py): a hold point off the wall
    from the autopilot's position estimate (an IMU-only fallback without one), then the
    post-collision policy's mode. Hold and LOITER capture the position 65-80 ms after the
    recovery ends, 1-3 cm from the wall while the vehicle still drifts back toward it."""

    hold_distance: float = num(0.15, 0.0, 5.0, "m", doc="the hold point's distance off the "
                               "contact point along ê_N, plus the margin of reach and reach_min "
                               "(0: hand back where it is); the Monte Carlo asks ≥ 0.10 m off "
                               "the wall 2 s later")
    reach: float = num(0.32, 0.0, 3.0, "m", doc="the bumpers' largest horizontal extent from "
                       "the CM, level (Navi: bumper centre 0.135 m × √2 + R_b 0.125 m, along a "
                       "diagonal)")
    reach_min: float = num(0.26, 0.0, 3.0, "m", doc="and their smallest (0.135 + 0.125 m, "
                           "along a body axis): reach - reach_min cos(tilt at contact) is added "
                           "to hold_distance, what the level vehicle at any heading may reach "
                           "further toward the wall than the tilted one that hit it (6 cm level, "
                           "14 cm at 45° of pitch)")
    policy: str = choice("hold", "hold", "land", "rtl", "resume", doc="what the autopilot flies "
                         "after the hand-back: 'hold' (PX4 Hold or Position, handback_mode; "
                         "ArduCopter its prior mode unless it flies back into the wall), "
                         "'land', 'rtl', or 'resume' (the mode flown before, a mission "
                         "included: it may fly the leg into the wall again)")
    approach_speed: float = num(0.5, 0.05, 5.0, "m/s", doc="PX4 flies a reference from where "
                                "the vehicle is to the hold point at this speed")
    approach_accel: float = num(3.0, 0.1, 10.0, "m/s²", doc="and this acceleration (0.3 g, "
                                "below the detector's 0.9 g floor: a step to the point asked for "
                                "more, and the re-armed detector took it for a wall); it also "
                                "sets where the vehicle's velocity stops it, the hold point if "
                                "that is far enough off the wall")
    arrive_tolerance: float = num(0.05, 0.01, 2.0, "m", doc="this close to the hold point: "
                                  "arrived (then the policy's mode holds there)")
    arrive_speed: float = num(0.2, 0.01, 5.0, "m/s", doc="and slower than this")
    handback_timeout: float = num(5.0, 0.5, 120.0, "s", doc="flying to the hold point this long "
                                  "before handing back anyway (WARNING)")
    position_timeout: float = num(0.2, 0.01, 5.0, "s", doc="a LOCAL_POSITION_NED older than "
                                  "this (IMU clock) is not valid: then the IMU-only fallback "
                                  "(10 messages at the 50 Hz requested)")
    fallback_tilt: float = num(0.25, 0.0, 0.5, "rad", doc="IMU-only fallback: this tilt toward "
                               "ê_N (14°) while the IMU's lower bound of the distance off the "
                               "wall (crp_onboard/away.py) is short of hold_distance")
    fallback_timeout: float = num(1.5, 0.1, 10.0, "s", doc="IMU-only fallback: this long before "
                                  "handing back anyway (WARNING)")


@dataclass
class VehicleParams:
    """When the pipeline may act: vehicle-state gating and stream health
    (crp_onboard.vehicle_state, .stream_health; ours: the thesis flew a tethered rig)."""

    require_armed: bool = flag(True, doc="detection only while the autopilot reports armed")
    require_in_air: bool = flag(True, doc="detection only while MAV_LANDED_STATE_IN_AIR: never "
                                "landed, on the ground, taking off or landing (ground "
                                "vibration, touch-down)")
    arm_delay: float = num(1.0, 0.0, 30.0, "s", doc="in the air this long after a take-off the "
                           "process watched before detection arms: lift-off and ground effect "
                           "are not a wall")
    state_timeout: float = num(3.0, 0.5, 60.0, "s", doc="this long (IMU clock) without the "
                               "autopilot's HEARTBEAT: the state is stale, detection off")
    min_rate: float = num(150.0, 1.0, 1000.0, "Hz", doc="slowest HIGHRES_IMU and attitude "
                          "stream detection accepts: (5.2) and the 8/12 ms indicators of "
                          "§5.3.1 assume 200 Hz")
    rate_window: float = num(1.0, 0.1, 10.0, "s", doc="a stream's rate is one over its median "
                             "interval over this window (a 20 Hz stream with one 5 ms pair in 20 "
                             "stays 20 Hz; lost datagrams stay gaps), and detection arms only "
                             "once a window is full")
    rate_hysteresis: float = num(0.2, 0.0, 0.9, doc="a stream that passed min_rate fails only "
                                 "below min_rate × (1 − this) (120 Hz): a stream at the limit "
                                 "does not flap detection on and off")
    detector_settle: float = num(1.0, 0.0, 60.0, "s", doc="unbroken IMU samples this long "
                                 "before detection may arm (a gap over "
                                 "identification.restart_after starts it again): a companion "
                                 "started in flight does not arm on its first sample")
    px4_takeover_modes: str = text("POSCTL, ALTCTL, HOLD, MISSION, RTL, OFFBOARD", doc="PX4 "
                                   "flight modes a collision is taken over in, comma-separated "
                                   "(PX4's names: HOLD is AUTO_LOITER, MISSION and RTL "
                                   "AUTO_MISSION and AUTO_RTL)")
    ardupilot_takeover_modes: str = text("ALT_HOLD, LOITER, POSHOLD, GUIDED, AUTO, RTL",
                                         doc="ArduCopter flight modes a collision is taken "
                                         "over in, comma-separated")
    manual_takeover: bool = flag(False, doc="also take over in the manual modes (PX4 MANUAL, "
                                 "STABILIZED, ACRO; ArduCopter STABILIZE, ACRO), where the pilot "
                                 "flies the attitude; said at start-up")
    text_repeat: float = num(10.0, 0.0, 3600.0, "s", doc="the same STATUSTEXT goes out at most "
                             "once in this time (slow streams sent 311 in a 335 s flight)")
    max_attitude_age: float = num(0.02, 0.001, 1.0, "s", doc="an IMU sample paired with an "
                                  "older attitude is dropped (4 samples)")
    ardupilot_handback: str = choice("prior", "prior", "loiter", "alt_hold", doc="ArduCopter's "
                                     "mode after recovery: 'prior' (the mode flown before), "
                                     "'loiter' or 'alt_hold'")
    ardupilot_fallback: str = choice("loiter", "loiter", "alt_hold", doc="ArduCopter, when the "
                                     "prior mode is unknown or one that may fly back into the "
                                     "wall (AUTO, GUIDED, RTL, LAND); 'alt_hold' without a "
                                     "position estimate")
# fmt: on


@dataclass
class PipelineParams:
    identification: IdentificationParams = field(default_factory=IdentificationParams)
    characterization: CharacterizationParams = field(default_factory=CharacterizationParams)
    reorientation: ReorientationParams = field(default_factory=ReorientationParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    handback: HandbackParams = field(default_factory=HandbackParams)
    fuzzy: dict = field(default_factory=dict)  # the Mamdani system, see crp_onboard.fuzzy
    source: str = ""


SECTIONS: dict[str, type] = {
    "identification": IdentificationParams,
    "characterization": CharacterizationParams,
    "reorientation": ReorientationParams,
    "vehicle": VehicleParams,
    "handback": HandbackParams,
}


def declarations(cls: type) -> dict[str, Field]:
    """A section's declared parameters, name → :class:`Field` (default included)."""
    out = {}
    for f in fields(cls):
        default = f.default if f.default_factory is MISSING else f.default_factory()
        out[f.name] = replace(f.metadata["spec"], default=default)
    return out


# Every key's kind, range and unit (keys are unique across sections)
SPEC: dict[str, Field] = {k: v for cls in SECTIONS.values() for k, v in declarations(cls).items()}


def range_of(key: str) -> tuple:
    """The allowed range (low, high) of a parameter, or its allowed strings."""
    f = SPEC[key]
    return f.choices if f.choices else (f.low, f.high)


def _schema(cls) -> dict[str, Field]:
    """The section's schema: every field optional, defaulting to its declared value."""
    return {name: replace(spec, optional=True) for name, spec in declarations(cls).items()}


def params_from_dict(data: dict, source: str = "<dict>") -> PipelineParams:
    """Validated :class:`PipelineParams` from a dict laid out like params/pipeline.toml."""
    problems: list[str] = []
    unknown = set(data) - set(SECTIONS) - {"fuzzy", "description"}
    if unknown:
        allowed = ", ".join([*SECTIONS, "fuzzy", "description"])
        problems.append(f"{source}: unknown section(s) {sorted(unknown)} (allowed: {allowed})")
    if "fuzzy" not in data:
        problems.append(f"{source}: missing section [fuzzy] (the Mamdani system)")
    out = PipelineParams(source=source)
    for name, cls in SECTIONS.items():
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
    from crp_onboard.vehicle_state import check_takeover_modes  # (it imports this module)

    problems = check_takeover_modes(out.vehicle, source)
    if problems:
        raise PipelineParamError("\n".join(problems))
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
