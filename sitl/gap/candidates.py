"""The library of candidate effects of ``crp gap``: each a few physically bounded parameters
and a way to put them into a simulation.

A :class:`Candidate` turns parameter values into a :class:`Change`: a vehicle (a parameter
mismatch, e.g. the contact stiffness) and ``sitl.effects.Effect`` plug-ins (an unmodelled
effect, e.g. rotor drag). Its parameters carry the grid the fit searches; every grid holds the
*nominal* value, at which the candidate changes nothing, so a fit can always say "none".

A user adds a candidate without editing this file::

    from sitl.gap.candidates import Candidate, Change, Parameter, register

    def build(values, ctx):
        return Change(ctx.vehicle, [MyEffect(values["gain"])])

    register(Candidate("my-effect", "propulsion", "what it models",
                       (Parameter("gain", "", (0.0, 0.5, 1.0, 2.0), nominal=0.0),), build))

and runs ``crp gap LOGDIR --effects-module my_effects`` (docs/gap-effects.md has a worked
example). ``crp gap effects`` lists the library.
"""

from __future__ import annotations

import importlib
import importlib.util
import itertools
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sitl.effects import Effect, RotorShutoffOnContact
from sitl.simulator import Wall
from sitl.unmodelled.aerodynamics import AirframeDrag, RotorDrag
from sitl.unmodelled.contact import TransverseCompliance
from sitl.unmodelled.mass import MassProperties
from sitl.unmodelled.propulsion import (
    ActuatorLatency,
    ContactThrustLoss,
    PerRotorMotorLag,
    RotorThrustSpread,
    WallEffect,
)
from sitl.unmodelled.sensing import (
    AttitudeEstimateError,
    ImuLatency,
    ImuLowPass,
    ImuMisalignment,
    SensorError,
)
from sitl.vehicle import Vehicle

MAX_PARAMETERS = 6
SUBSYSTEMS = (
    "contact mechanics",
    "propulsion",
    "mass properties",
    "sensing and estimation",
    "control and latency",
)


@dataclass(frozen=True)
class Parameter:
    """One fitted parameter: its start grid (in ``unit``), its physical bounds, and the value
    that changes nothing.

    ``nominal`` None means "the vehicle's own value", taken by ``nominal_of`` from the vehicle;
    the grid then always includes it. ``bounds`` (low, high) are what the parameter can
    physically be: the continuous fit starts inside the grid's span and widens towards them
    when it lands on the span's edge; a fit on a bound is reported as such. Without bounds the
    grid's span is the bound. ``centre`` is the value a ``star`` design holds this parameter at
    while another one is varied [nominal].
    """

    name: str
    unit: str
    grid: tuple[float, ...]
    nominal: float | None = None
    nominal_of: Callable[[Vehicle], float] | None = None
    bounds: tuple[float, float] | None = None
    centre: float | None = None

    def nominal_value(self, vehicle: Vehicle) -> float:
        if self.nominal_of is not None:
            return float(self.nominal_of(vehicle))
        return float(self.nominal if self.nominal is not None else 0.0)

    def grid_for(self, vehicle: Vehicle) -> tuple[float, ...]:
        return tuple(sorted({*map(float, self.grid), self.nominal_value(vehicle)}))

    def limits(self, vehicle: Vehicle) -> tuple[float, float]:
        """The physical bounds, always containing the grid."""
        g = self.grid_for(vehicle)
        if self.bounds is None:
            return g[0], g[-1]
        return min(float(self.bounds[0]), g[0]), max(float(self.bounds[1]), g[-1])

    def centre_value(self, vehicle: Vehicle) -> float:
        return float(self.centre) if self.centre is not None else self.nominal_value(vehicle)


@dataclass(frozen=True)
class Context:
    """What a candidate may need to build its change: the vehicle and the walls (NED)."""

    vehicle: Vehicle
    walls: tuple[Wall, ...]


@dataclass
class Change:
    vehicle: Vehicle
    effects: list[Effect]


@dataclass(frozen=True)
class Candidate:
    name: str
    subsystem: str  # one of SUBSYSTEMS
    description: str
    parameters: tuple[Parameter, ...]
    build: Callable[[dict[str, float], Context], Change]
    # optional: the true initial state (dict of sitl.gap.resim.TrialSetup's position, velocity,
    # quaternion, rates) given the values and the logged one, for an effect that changes what
    # the log reports of the state (e.g. a heading error in the attitude estimate)
    initial: Callable[[dict, dict[str, float]], dict] | None = None
    # "product": every combination of the parameters' grids; "star": the nominal point, the
    # centre (each parameter's centre value) and each parameter's grid with the others at the
    # centre (a family of many parameters, refined by the continuous fit)
    design: str = "product"

    def __post_init__(self) -> None:
        if self.subsystem not in SUBSYSTEMS:
            raise ValueError(
                f"candidate {self.name!r}: subsystem {self.subsystem!r} is not one "
                f"of {', '.join(SUBSYSTEMS)}"
            )
        if not self.parameters or len(self.parameters) > MAX_PARAMETERS:
            raise ValueError(f"candidate {self.name!r}: give 1 to {MAX_PARAMETERS} parameters")
        if self.design not in ("product", "star"):
            raise ValueError(f"candidate {self.name!r}: design must be 'product' or 'star'")

    def nominal(self, vehicle: Vehicle) -> dict[str, float]:
        return {p.name: p.nominal_value(vehicle) for p in self.parameters}

    def grid(self, vehicle: Vehicle) -> list[dict[str, float]]:
        """The start grid: the product of the parameters' grids, or the star design."""
        names = [p.name for p in self.parameters]
        axes = [p.grid_for(vehicle) for p in self.parameters]
        if self.design == "product":
            return [dict(zip(names, pt, strict=True)) for pt in itertools.product(*axes)]
        centre = {p.name: p.centre_value(vehicle) for p in self.parameters}
        points = [self.nominal(vehicle), centre]
        for p, axis in zip(self.parameters, axes, strict=True):
            points += [{**centre, p.name: x} for x in axis]
        unique: list[dict[str, float]] = []
        for pt in points:
            if pt not in unique:
                unique.append(pt)
        return unique

    def limits(self, vehicle: Vehicle) -> dict[str, tuple[float, float]]:
        return {p.name: p.limits(vehicle) for p in self.parameters}


LIBRARY: dict[str, Candidate] = {}


def register(candidate: Candidate) -> Candidate:
    """Add a candidate to the library (a later one of the same name replaces it)."""
    LIBRARY[candidate.name] = candidate
    return candidate


def load_plugins(specs: list[str]) -> list[str]:
    """Import user modules (a module name or a .py path) that ``register`` candidates."""
    loaded = []
    for spec in specs:
        before = set(LIBRARY)
        if spec.endswith(".py"):
            path = Path(spec)
            if not path.exists():
                raise ValueError(f"--effects-module {spec}: no such file")
            mod_spec = importlib.util.spec_from_file_location(path.stem, path)
            module = importlib.util.module_from_spec(mod_spec)
            sys.modules[path.stem] = module  # importable by name (and picklable) from now on
            mod_spec.loader.exec_module(module)
        else:
            try:
                importlib.import_module(spec)
            except ImportError as exc:
                raise ValueError(f"--effects-module {spec}: cannot import it ({exc})") from None
        added = sorted(set(LIBRARY) - before)
        if not added:
            raise ValueError(
                f"--effects-module {spec}: it registered no candidate "
                "(call sitl.gap.candidates.register)"
            )
        loaded += added
    return loaded


def apply(ctx: Context, chosen: list[tuple[str, dict[str, float]]]) -> Change:
    """The vehicle and effects for several candidates at once, applied in order."""
    change = Change(ctx.vehicle, [])
    for name, values in chosen:
        cand = LIBRARY[name]
        values = {**cand.nominal(ctx.vehicle), **values}  # a parameter not given: nominal
        c = cand.build(values, Context(change.vehicle, ctx.walls))
        change = Change(c.vehicle, change.effects + c.effects)
    return change


# ----- the built-in library ----------------------------------------------------------------
def _rotor_shutoff(v, ctx):
    if v["rate"] <= 0.0:
        return Change(ctx.vehicle, [])
    return Change(ctx.vehicle, [RotorShutoffOnContact((1.0 / v["rate"],) * 4)])


def _thrust_loss(v, ctx):
    if v["fraction"] <= 0.0:
        return Change(ctx.vehicle, [])
    eff = ContactThrustLoss(
        v["fraction"], v["onset"] * 1e-3, v["recovery"] * 1e-3, v["others"], v["min_speed"]
    )  # ms → s
    return Change(ctx.vehicle, [eff])


def _wall_effect(v, ctx):
    if v["coefficient"] == 0.0:
        return Change(ctx.vehicle, [])
    eff = WallEffect(v["coefficient"], ctx.vehicle.rotor_pos, ctx.vehicle.bumper_radius, ctx.walls)
    return Change(ctx.vehicle, [eff])


def _rotor_drag(v, ctx):
    if v["coefficient"] == 0.0:
        return Change(ctx.vehicle, [])
    return Change(
        ctx.vehicle, [RotorDrag(v["coefficient"], ctx.vehicle.rotor_pos, ctx.vehicle.k_t)]
    )


def _airframe_drag(v, ctx):
    return Change(ctx.vehicle, [AirframeDrag(v["cd_area"])] if v["cd_area"] > 0 else [])


def _transverse(v, ctx):
    c = v["compliance"] * 1e-3  # mm/N → m/N
    return Change(ctx.vehicle, [TransverseCompliance(c, ctx.walls)] if c > 0 else [])


def _stiffness(v, ctx):
    veh = ctx.vehicle
    return Change(
        replace(
            veh, k_contact=veh.k_contact * v["k_scale"], n_contact=veh.n_contact * v["n_scale"]
        ),
        [],
    )


def _restitution(v, ctx):
    return Change(replace(ctx.vehicle, restitution=v["e"]), [])


def _friction(v, ctx):
    return Change(ctx.vehicle.with_friction(v["mu_c"]), [])


def _motor(v, ctx):
    latency = v["latency"] * 1e-3
    effects = [ActuatorLatency(latency)] if latency > 0 else []
    spread = [v.get(k, 0.0) * 1e-3 for k in ("tau_roll", "tau_pitch", "tau_diagonal")]
    if any(spread):
        # one time constant per rotor: the effect's lag, the physics on ideal motors
        lag = PerRotorMotorLag(v["time_constant"], *spread)
        return Change(replace(ctx.vehicle, motor_tau=v["time_constant"]), [*effects, lag])
    return Change(replace(ctx.vehicle, motor_tau=v["time_constant"]), effects)


def _imu_position(v, ctx):
    veh = ctx.vehicle
    offset = np.array([v["dx"], v["dy"], v["dz"]]) * 1e-3  # mm → m
    return Change(replace(veh, imu=replace(veh.imu, position=veh.imu.position + offset)), [])


def _misalignment(v, ctx):
    if v["roll"] == 0.0 and v["pitch"] == 0.0:
        return Change(ctx.vehicle, [])
    eff = ImuMisalignment(math.radians(v["roll"]), math.radians(v["pitch"]))
    return Change(ctx.vehicle, [eff])


def _imu_latency(v, ctx):
    latency, tau = v["latency"] * 1e-3, v.get("filter", 0.0) * 1e-3
    # the filter acts on the sensor's output, the latency on its way to the autopilot
    effects = ([ImuLowPass(tau)] if tau > 0 else []) + (
        [ImuLatency(latency)] if latency > 0 else []
    )
    return Change(ctx.vehicle, effects)


def _estimate_initial(state: dict, v: dict[str, float]) -> dict:
    # the logged attitude is the estimate: offset ⊗ q_true; the lag is in steady state at rest
    from sitl.rotations import quat_from_euler, quat_multiply

    undo = quat_from_euler(0.0, 0.0, -math.radians(v["heading_error"]))
    return {**state, "quaternion": tuple(quat_multiply(undo, np.asarray(state["quaternion"])))}


def _estimate(v, ctx):
    if v["lag"] == 0.0 and v["heading_error"] == 0.0:
        return Change(ctx.vehicle, [])
    eff = AttitudeEstimateError(v["lag"] * 1e-3, math.radians(v["heading_error"]))
    return Change(ctx.vehicle, [eff])


def _mass_properties(v, ctx):
    d = np.array([v["cm_x"], v["cm_y"], v["cm_z"]]) * 1e-3  # mm → m
    if not d.any() and v["mass"] == 1.0 and v["inertia"] == 1.0:
        return Change(ctx.vehicle, [])
    return Change(ctx.vehicle, [MassProperties(d, v["mass"], v["inertia"])])


def _sensor(kind: str):
    """build() of a per-axis sensor error: kind is gyro/accel and scale/bias."""
    sensor, error = kind.split("-")
    unit = {"scale": 0.01, "bias": math.radians(1.0) if sensor == "gyro" else 1.0}[error]

    def build(v, ctx):
        x = np.array([v["x"], v["y"], v["z"]]) * unit  # % → fraction, deg/s → rad/s
        if not x.any():
            return Change(ctx.vehicle, [])
        return Change(ctx.vehicle, [SensorError(**{f"{sensor}_{error}": x})])

    return build


def _rotor_spread(v, ctx):
    x = np.array([v["roll"], v["pitch"], v["diagonal"], v["common"]]) * 0.01  # % → fraction
    return Change(ctx.vehicle, [RotorThrustSpread(*x)] if x.any() else [])


def _axes(unit: str, grid: tuple[float, ...], bound: float) -> tuple[Parameter, ...]:
    return tuple(Parameter(a, unit, grid, nominal=0.0, bounds=(-bound, bound)) for a in "xyz")


_SENSOR_AXES = {
    "gyro-scale": ("%", (-6.0, 6.0), 30.0, "gyroscope scale-factor error per axis"),
    "accel-scale": ("%", (-6.0, 6.0), 30.0, "accelerometer scale-factor error per axis"),
    "gyro-bias": ("deg/s", (-1.5, 1.5), 10.0, "gyroscope bias per axis"),
    "accel-bias": ("m/s²", (-0.5, 0.5), 3.0, "accelerometer bias per axis"),
}

for _c in (
    Candidate(
        "rotor-shutoff",
        "propulsion",
        "every rotor's speed decays to zero after first contact (ESC safety power-off or "
        "stall, §4.1.4); rate = 1/τ of the decay",
        (
            Parameter(
                "rate", "1/s", (1.0, 2.0, 4.0, 8.0, 16.0, 32.0), nominal=0.0, bounds=(0.0, 200.0)
            ),
        ),
        _rotor_shutoff,
    ),
    Candidate(
        "contact-thrust-loss",
        "propulsion",
        "rotors whose bumper touches lose this fraction of thrust (§4.2.3), the others "
        "`others` times as much while any bumper touches; the loss sets in and recovers "
        "with first-order time constants onset and recovery; only on contacts at min_speed "
        "or faster",
        (
            Parameter(
                "fraction",
                "",
                (0.15, 0.3, 0.45, 0.6, 0.8, 1.0),
                nominal=0.0,
                bounds=(0.0, 1.0),
                centre=0.5,
            ),
            Parameter("onset", "ms", (10.0, 30.0), nominal=0.0, bounds=(0.0, 200.0)),
            Parameter("recovery", "ms", (20.0, 80.0, 200.0), nominal=0.0, bounds=(0.0, 1000.0)),
            Parameter("others", "", (0.3, 0.7), nominal=0.0, bounds=(0.0, 1.0)),
            Parameter("min_speed", "m/s", (1.6, 2.1), nominal=0.0, bounds=(0.0, 4.0)),
        ),
        _thrust_loss,
        design="star",
    ),
    Candidate(
        "wall-effect",
        "propulsion",
        "thrust gain 1 + c (R/d)² of each rotor at distance d from the wall (§6.2)",
        (
            Parameter(
                "coefficient",
                "",
                (-0.3, -0.2, -0.1, 0.1, 0.2, 0.3),
                nominal=0.0,
                bounds=(-0.5, 0.5),
            ),
        ),
        _wall_effect,
    ),
    Candidate(
        "rotor-drag",
        "propulsion",
        "rotor drag and blade flapping: in-plane force −c·T·v⊥ at each hub (§6.2)",
        (
            Parameter(
                "coefficient",
                "s/m",
                (0.01, 0.02, 0.04, 0.06, 0.09, 0.13),
                nominal=0.0,
                bounds=(0.0, 0.2),
            ),
        ),
        _rotor_drag,
    ),
    Candidate(
        "airframe-drag",
        "propulsion",
        "quadratic drag −½ρ C_D·A |v| v of airframe and bumpers",
        (
            Parameter(
                "cd_area",
                "m²",
                (0.02, 0.04, 0.08, 0.12, 0.18, 0.26),
                nominal=0.0,
                bounds=(0.0, 0.5),
            ),
        ),
        _airframe_drag,
    ),
    Candidate(
        "rotor-spread",
        "propulsion",
        "per-rotor k_t: starboard vs port (roll), front vs rear (pitch), one diagonal vs the "
        "other (the three leave the total thrust unchanged), and common to all four",
        (
            Parameter("roll", "%", (-5.0, 5.0), nominal=0.0, bounds=(-25.0, 25.0)),
            Parameter("pitch", "%", (-5.0, 5.0), nominal=0.0, bounds=(-25.0, 25.0)),
            Parameter("diagonal", "%", (-5.0, 5.0), nominal=0.0, bounds=(-25.0, 25.0)),
            Parameter("common", "%", (-5.0, 5.0), nominal=0.0, bounds=(-25.0, 25.0)),
        ),
        _rotor_spread,
        design="star",
    ),
    Candidate(
        "transverse-compliance",
        "contact mechanics",
        "bumpers bend along body z under load, moving the contact point (§4.1.5)",
        (
            Parameter(
                "compliance",
                "mm/N",
                (0.1, 0.2, 0.4, 0.7, 1.0, 1.5),
                nominal=0.0,
                bounds=(0.0, 2.0),
            ),
        ),
        _transverse,
    ),
    Candidate(
        "contact-stiffness",
        "contact mechanics",
        "Hunt–Crossley k and n of (2.10) off by these factors",
        (
            Parameter("k_scale", "×", (0.4, 0.65, 1.6, 2.5), nominal=1.0, bounds=(0.1, 10.0)),
            Parameter("n_scale", "×", (0.8, 1.25), nominal=1.0, bounds=(0.5, 2.0)),
        ),
        _stiffness,
        design="star",
    ),
    Candidate(
        "contact-restitution",
        "contact mechanics",
        "coefficient of restitution e of (2.11)",
        (
            Parameter(
                "e",
                "",
                (0.3, 0.5, 0.65, 0.8, 0.97),
                nominal_of=lambda v: v.restitution,
                bounds=(0.05, 0.99),
            ),
        ),
        _restitution,
    ),
    Candidate(
        "wall-friction",
        "contact mechanics",
        "Coulomb friction coefficient μ_C of (2.14)",
        (
            Parameter(
                "mu_c",
                "",
                (0.0, 0.1, 0.2, 0.45, 0.6, 0.8),
                nominal_of=lambda v: v.mu_c,
                bounds=(0.0, 1.5),
            ),
        ),
        _friction,
    ),
    Candidate(
        "mass-properties",
        "mass properties",
        "centre of mass off by (cm_x, cm_y, cm_z) FRD, mass and inertia off by factors; the "
        "autopilot keeps the vehicle file's values",
        (
            Parameter("cm_x", "mm", (-20.0, 20.0), nominal=0.0, bounds=(-60.0, 60.0)),
            Parameter("cm_y", "mm", (-20.0, 20.0), nominal=0.0, bounds=(-60.0, 60.0)),
            Parameter("cm_z", "mm", (-30.0, 30.0), nominal=0.0, bounds=(-80.0, 80.0)),
            Parameter("mass", "×", (0.9, 1.1), nominal=1.0, bounds=(0.7, 1.4)),
            Parameter("inertia", "×", (0.7, 1.4), nominal=1.0, bounds=(0.4, 2.5)),
        ),
        _mass_properties,
        design="star",
    ),
    Candidate(
        "motor-dynamics",
        "control and latency",
        "first-order motor time constant, its rotor-to-rotor spread, and actuator latency",
        (
            Parameter(
                "time_constant",
                "s",
                (0.02, 0.05, 0.1),
                nominal_of=lambda v: v.motor_tau,
                bounds=(0.0, 0.2),
                centre=0.04,  # the star's spreads are tried about a typical 40 ms motor
            ),
            Parameter("latency", "ms", (10.0, 20.0, 40.0), nominal=0.0, bounds=(0.0, 100.0)),
            # rotor-to-rotor spread of the time constant, rotor-spread's patterns: starboard
            # slower (roll), front slower (pitch), one diagonal slower
            *(
                Parameter(f"tau_{axis}", "ms", (-10.0, 10.0), nominal=0.0, bounds=(-50.0, 50.0))
                for axis in ("roll", "pitch", "diagonal")
            ),
        ),
        _motor,
        design="star",
    ),
    Candidate(
        "imu-position",
        "sensing and estimation",
        "accelerometer position r_S of (5.7) off by (dx, dy, dz), FRD",
        (
            Parameter("dx", "mm", (-40.0, -20.0, 20.0, 40.0), nominal=0.0, bounds=(-100.0, 100.0)),
            Parameter("dy", "mm", (-30.0, 30.0), nominal=0.0, bounds=(-100.0, 100.0)),
            Parameter(
                "dz",
                "mm",
                (-60.0, -40.0, -20.0, 20.0, 40.0, 60.0),
                nominal=0.0,
                bounds=(-120.0, 120.0),
            ),
        ),
        _imu_position,
        design="star",
    ),
    Candidate(
        "imu-misalignment",
        "sensing and estimation",
        "IMU mounted rotated by (roll, pitch) from the body axes",
        (
            Parameter("roll", "deg", (-4.0, -2.0, 2.0, 4.0), nominal=0.0, bounds=(-10.0, 10.0)),
            Parameter("pitch", "deg", (-4.0, -2.0, 2.0, 4.0), nominal=0.0, bounds=(-10.0, 10.0)),
        ),
        _misalignment,
        design="star",
    ),
    Candidate(
        "imu-latency",
        "sensing and estimation",
        "IMU samples arrive late, stamped as current (any latency: a fractional delay), after "
        "a first-order low-pass filter of time constant `filter` (an IMU filter the file does "
        "not know: it delays and smooths)",
        (
            Parameter(
                "latency",
                "ms",
                (5.0, 10.0, 15.0, 20.0, 30.0, 40.0),
                nominal=0.0,
                bounds=(0.0, 100.0),
            ),
            Parameter("filter", "ms", (4.0, 8.0, 16.0), nominal=0.0, bounds=(0.0, 60.0)),
        ),
        _imu_latency,
        design="star",
    ),
    *(
        Candidate(
            name,
            "sensing and estimation",
            f"{what} (FRD x, y, z)",
            _axes(unit, grid, bound),
            _sensor(name),
            design="star",
        )
        for name, (unit, grid, bound, what) in _SENSOR_AXES.items()
    ),
    Candidate(
        "attitude-estimate",
        "sensing and estimation",
        "attitude estimate lags (first order) and is off in heading",
        (
            Parameter("lag", "ms", (20.0, 50.0, 100.0), nominal=0.0, bounds=(0.0, 500.0)),
            Parameter(
                "heading_error", "deg", (-6.0, -3.0, 3.0, 6.0), nominal=0.0, bounds=(-30.0, 30.0)
            ),
        ),
        _estimate,
        initial=_estimate_initial,
        design="star",
    ),
):
    register(_c)
