"""The calibrated model: what ``crp gap`` found, in a file the simulator loads (``model.toml``).

``crp gap LOGDIR --out OUT`` writes ``OUT/model.toml``; ``crp simulate``, ``crp sitl``,
``crp demo`` and ``crp montecarlo`` take it with ``--model FILE`` and fly the vehicle as the
logs showed it: the vehicle file plus the named effects at their fitted values. The file::

    # crp calibrated model (docs/gap.md, "The calibrated model")
    format = 1
    vehicle = "navi"                 # the vehicle file the logs were diagnosed against

    [diagnosis]                      # where it came from (informational, but validated)
    logs = "/data/flights/manifest.toml"
    verdict = "rotor-drag"           # "" when nothing was named
    status = "named"                 # named | no effect needed | low confidence | unexplained
    seed = 0                         # the noise replicas' seed (crp gap --seed)
    replicas = 6
    gap_before = 1.42                # noise σ, the nominal model's systematic gap

    [sensor_noise]                   # optional: the IMU noise the logs measured, as factors on
    accel = 1.0                      # the vehicle file's standard deviations (1: the file's,
    gyro = 1.0                       # or not measured); applied with the effects

    [vehicle_changes]                # optional: the vehicle file's parameters the effects
    motor_tau = { nominal = 0.0, calibrated = 0.04 }   # change; checked against them on load

    [[effect]]                       # applied in this order (forward selection's)
    name = "rotor-drag"              # a library family (crp gap effects)
    heldout_shrink = 0.96            # of the held-out gap, leave-one-out
    p = 0.002                        # one-sided Wilcoxon p of the held-out improvement
    [effect.params.coefficient]      # every parameter of the family
    value = 0.0499                   # within the family's physical bounds
    std = 0.0012                     # jackknife over the folds' chosen points (0 when every
                                     # fold chose the same one: a lower bound)
    unit = "s/m"                     # the family's unit of it

Every key is checked by the one validator of crp (``crp_onboard.paramspec``), each parameter
against its family's physical bounds for this vehicle, and every problem is reported at once
on one line. A diagnosis that names nothing still writes a model: the vehicle file alone, with
its status, so that "calibrated" and "nominal" are the same model by construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from sitl.paramfile import Field, ParamError, read_toml, validate

FORMAT = 1
STATUSES = ("named", "no effect needed", "low confidence", "unexplained")

TOP = {
    "format": Field("int", low=FORMAT, high=FORMAT, description="the file's format version"),
    "vehicle": Field("str", description="params/vehicles name or vehicle TOML path"),
    "diagnosis": {
        "logs": Field("str", optional=True, default="", description="the manifest diagnosed"),
        "verdict": Field("str", optional=True, default="", description="the named effect"),
        "status": Field("str", choices=STATUSES, description="crp gap's verdict status"),
        "seed": Field("int", low=0, optional=True, default=0, description="replica seed"),
        "replicas": Field("int", low=0, optional=True, default=0, description="per trial"),
        "gap_before": Field("float", low=0.0, unit="noise σ", optional=True, default=math.nan),
    },
    # the IMU's noise levels as the logs measured them, as factors on the vehicle file's
    # standard deviations (sitl.gap.noise); applied to the vehicle with the effects
    "sensor_noise": {
        "accel": Field("float", low=0.01, high=100.0, optional=True, default=1.0, unit="×"),
        "gyro": Field("float", low=0.01, high=100.0, optional=True, default=1.0, unit="×"),
    },
}
EFFECT = {
    "name": Field("str", description="a library family (crp gap effects)"),
    "heldout_shrink": Field("float", low=-1e6, high=1.0, optional=True, default=math.nan),
    "p": Field("float", low=0.0, high=1.0, optional=True, default=math.nan),
}
# the Vehicle fields a model may report as changed (name and source are not parameters)
_SKIP = ("name", "source")


@dataclass(frozen=True)
class CalibratedModel:
    """A validated ``model.toml``: the base vehicle and the effects, in order."""

    path: Path
    vehicle: str
    effects: tuple[tuple[str, dict[str, float]], ...]
    diagnosis: dict = field(default_factory=dict)
    uncertainty: dict = field(default_factory=dict)  # effect → {param: std}
    noise: tuple[float, float] = (1.0, 1.0)  # accelerometer, gyroscope σ factors

    def change(self, walls, vehicle=None):
        """The vehicle and fresh ``sitl.effects.Effect`` objects of the model against
        ``walls`` (some effects depend on the wall: the wall effect, transverse compliance);
        ``vehicle`` replaces the model's base (the same file, already loaded)."""
        from sitl.gap.candidates import Context, apply
        from sitl.vehicle import load_vehicle

        base = vehicle if vehicle is not None else load_vehicle(self.vehicle)
        base = with_noise(base, *self.noise)
        return apply(Context(base, tuple(walls)), [(n, dict(v)) for n, v in self.effects])

    def describe(self) -> str:
        """One line: the model's vehicle and effects, for a command's banner."""
        if not self.effects:
            return f"{self.path}: {self.vehicle} as its file ({self.diagnosis.get('status')})"
        eff = "; ".join(
            f"{n} " + ", ".join(f"{k} {x:.4g}" for k, x in v.items()) for n, v in self.effects
        )
        return f"{self.path}: {self.vehicle} + {eff}"


def with_noise(vehicle, accel: float = 1.0, gyro: float = 1.0):
    """``vehicle`` with its IMU noise standard deviations times ``accel`` (Q_acc of §5.2 times
    accel²) and ``gyro``; the same object when both are 1."""
    from dataclasses import replace

    if accel == 1.0 and gyro == 1.0:
        return vehicle
    imu = replace(
        vehicle.imu,
        accel_covariance=vehicle.imu.accel_covariance * accel**2,
        gyro_noise_std=vehicle.imu.gyro_noise_std * gyro,
    )
    return replace(vehicle, imu=imu)


def _effect_schema(name: str, vehicle) -> dict:
    """The schema of one [[effect]]: its family's parameters, each a table of value (within
    the family's physical bounds for ``vehicle``), std and unit."""
    from sitl.gap.candidates import LIBRARY

    params = {}
    for p in LIBRARY[name].parameters:
        lo, hi = p.limits(vehicle)
        params[p.name] = {
            "value": Field("float", low=lo, high=hi, unit=p.unit),
            "std": Field("float", low=0.0, unit=p.unit, optional=True, default=math.nan),
            "unit": Field("str", choices=(p.unit,), optional=True, default=p.unit),
        }
    return {**EFFECT, "params": params}


def vehicle_changes(base, changed) -> dict[str, tuple]:
    """The vehicle parameters (``sitl.vehicle.Vehicle`` fields, ``imu.<field>`` for the IMU's)
    that differ between ``base`` and ``changed``: name → (nominal, calibrated)."""
    out: dict[str, tuple] = {}

    def walk(a, b, prefix: str) -> None:
        for f in fields(a):
            if f.name in _SKIP:
                continue
            x, y = getattr(a, f.name), getattr(b, f.name)
            if hasattr(x, "__dataclass_fields__"):
                walk(x, y, f"{prefix}{f.name}.")
            elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
                if not np.array_equal(np.asarray(x), np.asarray(y)):
                    out[prefix + f.name] = (np.asarray(x).tolist(), np.asarray(y).tolist())
            elif x != y:
                out[prefix + f.name] = (x, y)

    walk(base, changed, "")
    return out


def load_model(path: str | Path) -> CalibratedModel:
    """Read and validate a ``model.toml``; ParamError (one line, every problem) if it is not
    a valid model: the keys, the vehicle, every effect's name and parameters against their
    bounds, and the [vehicle_changes] against what the effects make of the vehicle."""
    from sitl.gap.candidates import LIBRARY
    from sitl.simulator import Wall
    from sitl.vehicle import load_vehicle

    path = Path(path)
    where = str(path)
    if path.is_dir():
        raise ParamError(f"--model {path}: a folder, not a model.toml")
    data = read_toml(path, "model file")
    raw_effects = data.pop("effect", [])
    raw_changes = data.pop("vehicle_changes", None)
    data.setdefault("sensor_noise", {})
    top, problems = validate(data, TOP, where)
    if problems:
        raise ParamError("; ".join(problems))
    vehicle_ref = top["vehicle"]
    if vehicle_ref.endswith(".toml") and not Path(vehicle_ref).is_absolute():
        vehicle_ref = str((path.parent / vehicle_ref).resolve())
    try:
        vehicle = load_vehicle(vehicle_ref)
    except ParamError as exc:
        text = str(exc).replace("\n", "; ")
        raise ParamError(f"{where}: vehicle {top['vehicle']!r}: {text}") from None
    if not isinstance(raw_effects, list):
        raise ParamError(f"{where}: 'effect' must be an array of tables ([[effect]])")
    effects, uncertainty = [], {}
    for i, raw in enumerate(raw_effects):
        if not isinstance(raw, dict):
            problems.append(f"{where}: effect[{i}] is not a table")
            continue
        name = raw.get("name")
        if name not in LIBRARY:
            problems.append(
                f"{where}: effect[{i}].name {name!r} is not a library family (crp gap effects "
                "lists them; a plug-in's must be importable)"
            )
            continue
        if any(name == n for n, _ in effects):
            problems.append(f"{where}: effect[{i}]: {name!r} appears twice")
            continue
        e, p = validate(raw, _effect_schema(name, vehicle), where, prefix=f"effect[{i}].")
        problems += p
        if not p:
            effects.append((name, {k: v["value"] for k, v in e["params"].items()}))
            uncertainty[name] = {k: v["std"] for k, v in e["params"].items()}
    d = top["diagnosis"]
    if d["verdict"] and d["verdict"] not in [n for n, _ in effects] and not problems:
        problems.append(f"{where}: diagnosis.verdict {d['verdict']!r} is not among the effects")
    if problems:
        raise ParamError("; ".join(problems))
    noise = (top["sensor_noise"]["accel"], top["sensor_noise"]["gyro"])
    model = CalibratedModel(path, vehicle_ref, tuple(effects), d, uncertainty, noise)
    if raw_changes is not None:
        problems += _check_changes(raw_changes, vehicle, model.change([Wall.thesis()], vehicle),
                                   where)  # fmt: skip
    if problems:
        raise ParamError("; ".join(problems))
    return model


def _check_changes(raw, vehicle, change, where: str) -> list[str]:
    """[vehicle_changes] against what the effects make of the vehicle: the table is derived,
    so a hand edit of one side alone is an error, not a silent choice between them."""
    if not isinstance(raw, dict):
        return [f"{where}: [vehicle_changes] must be a table"]
    actual = vehicle_changes(vehicle, change.vehicle)
    problems = []
    for key, entry in raw.items():
        if not isinstance(entry, dict) or "calibrated" not in entry:
            problems.append(f"{where}: vehicle_changes.{key} must be {{ nominal = …, "
                            "calibrated = … }")  # fmt: skip
            continue
        if key not in actual:
            problems.append(
                f"{where}: vehicle_changes.{key}: the effects do not change it (the table "
                "follows from the [[effect]] values; edit those)"
            )
            continue
        try:
            ok = np.allclose(np.asarray(entry["calibrated"], float), actual[key][1], rtol=1e-6,
                             atol=1e-12)  # fmt: skip
        except (TypeError, ValueError):
            ok = False
        if not ok:
            problems.append(
                f"{where}: vehicle_changes.{key} = {entry['calibrated']!r}, but the effects "
                f"give {actual[key][1]!r} (the table follows from the [[effect]] values)"
            )
    missing = sorted(set(actual) - set(raw))
    if missing:
        problems.append(f"{where}: [vehicle_changes] lacks {', '.join(missing)}, which the "
                        "effects change")  # fmt: skip
    return problems


# ----- writing ---------------------------------------------------------------------------------
def _toml(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + " }"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else "nan"
    return str(v)


def _key(name: str) -> str:
    """A TOML key: quoted when it holds a dot (``imu.position`` is one key, not a table)."""
    return _toml(name) if "." in name else name


def model_effects(rep: dict) -> list[dict]:
    """The named effects of a report (``diagnose``'s), in selection order: the verdict's, and
    those forward selection added, each with its fitted parameters (value, std, unit), held-out
    shrink and p. Empty when nothing was named."""
    return rep.get("model", {}).get("effects", []) if rep.get("verdict") else []


def write_model(rep: dict, path: Path, vehicle_ref: str) -> Path:
    """Write ``model.toml`` from a ``crp gap`` report (see the module docstring); the file is
    then read back through :func:`load_model`, so a model that is written is one that loads."""
    from sitl.gap.candidates import Context, apply
    from sitl.simulator import Wall
    from sitl.vehicle import load_vehicle

    effects = model_effects(rep)
    base = load_vehicle(vehicle_ref)
    used = rep.get("noise", {}).get("used", {})
    scale = (float(used.get("accel", 1.0)), float(used.get("gyro", 1.0)))
    chosen = [(e["name"], {k: p["value"] for k, p in e["params"].items()}) for e in effects]
    change = apply(Context(with_noise(base, *scale), (Wall.thesis(),)), chosen)
    lines = [
        '# crp calibrated model, written by crp gap (docs/gap.md, "The calibrated model").',
        "# Load it with --model in crp simulate, crp sitl, crp demo and crp montecarlo.",
        f"format = {FORMAT}",
        f"vehicle = {_toml(vehicle_ref)}",
        "",
        "[diagnosis]",
        f"logs = {_toml(rep.get('manifest', ''))}",
        f"verdict = {_toml(rep.get('verdict') or '')}",
        f"status = {_toml(rep['status'])}",
        f"seed = {int(rep.get('seed', 0))}",
        f"replicas = {int(rep.get('replicas', 0))}",
    ]
    gap = float(rep["where"]["gap"])
    if math.isfinite(gap):  # NaN when no trial had a gap to measure: the key is left out
        lines.append(f"gap_before = {_toml(max(gap, 0.0))}")
    lines += ["", "# the IMU noise the logs measured, factors on the vehicle file's σ (1: the "
              "file's)", "[sensor_noise]", f"accel = {_toml(scale[0])}",
              f"gyro = {_toml(scale[1])}"]  # fmt: skip
    changes = vehicle_changes(base, change.vehicle)
    if changes:
        lines += ["", "# the vehicle file's parameters the effects below change (checked on load)",
                  "[vehicle_changes]"]  # fmt: skip
        lines += [f"{_key(k)} = {_toml({'nominal': a, 'calibrated': b})}"
                  for k, (a, b) in changes.items()]  # fmt: skip
    for e in effects:
        lines += ["", "[[effect]]", f"name = {_toml(e['name'])}"]
        lines += [f"heldout_shrink = {_toml(float(e['shrink']))}", f"p = {_toml(float(e['p']))}"]
        for k, p in e["params"].items():
            lines += [f"[effect.params.{k}]", f"value = {_toml(float(p['value']))}",
                      f"std = {_toml(float(p['std']))}", f"unit = {_toml(p['unit'])}"]  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    load_model(path)
    return path


def load_for_command(path: str | None, vehicle: str | None, option: str = "--vehicle"):
    """``--model`` and ``--vehicle`` of a command: (model or None, the vehicle to fly). The
    model's vehicle unless ``vehicle`` is given, which must then be the same file."""
    if not path:
        return None, vehicle
    model = load_model(path)
    if vehicle is not None and not _same_vehicle(vehicle, model.vehicle):
        raise ParamError(f"{option} {vehicle} is not the model's vehicle {model.vehicle!r} "
                         f"({path}); drop {option} or diagnose that vehicle")  # fmt: skip
    return model, model.vehicle


def _same_vehicle(a: str, b: str) -> bool:
    from sitl.paramfile import resolve

    try:
        return resolve(a, "vehicles").resolve() == resolve(b, "vehicles").resolve()
    except ParamError:
        return False
