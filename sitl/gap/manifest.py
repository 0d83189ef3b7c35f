"""The manifest of a folder of trial logs: ``manifest.toml`` beside the logs.

::

    vehicle = "navi"                 # params/vehicles name, or a vehicle TOML (path relative here)
    pipeline = "pipeline.toml"       # optional: the onboard parameters flown [params/pipeline.toml]
    companion = true                 # optional: crp onboard ran in the flights [true]

    [wall]
    normal = [-1.0, 0.0, 0.0]        # NED unit normal pointing into free space
    point = [1.5, 0.0, 0.0]          # m NED, any point on the wall

    [setup]
    mode = "attitude"                # "attitude": altitude mode holding an attitude (§3.1.2)
                                     # "position": position mode flying to `target` (§4.2.2)
    before_contact = 0.5             # s of log re-simulated before first contact [0.5]
    after_contact = 0.8              # s after it [0.8]
    target = [2.3, 0.0, -2.0]        # m NED, mode "position" (or per trial)

    [[trial]]
    log = "t01.tlog"
    hold_attitude_deg = [0.0, -12.0] # optional, mode "attitude": roll, pitch held [the logged
                                     # attitude at the start of the re-simulation]
    altitude = 2.0                   # optional: m above home held [the logged height there]
    target = [2.3, 0.0, -2.0]        # optional, mode "position"
    seed = 11                        # optional: the IMU noise seed of a simulated "flight"

Every problem in the file is reported at once, with the key and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from sitl.paramfile import Field, ParamError, tomllib, validate

TOP = {
    "vehicle": Field("str"),
    "pipeline": Field("str", optional=True, default=None),
    "companion": Field("bool", optional=True, default=True),
    "wall": {
        "normal": Field("array", shape=(3,), low=-1.0, high=1.0, unit="NED unit vector"),
        "point": Field("array", shape=(3,), low=-1e4, high=1e4, unit="m NED"),
    },
    "setup": {
        "mode": Field("str", choices=("attitude", "position")),
        "before_contact": Field("float", low=0.05, high=10.0, unit="s", optional=True, default=0.5),
        "after_contact": Field("float", low=0.2, high=10.0, unit="s", optional=True, default=0.8),
        "target": Field("array", shape=(3,), low=-1e4, high=1e4, unit="m NED", optional=True),
    },
}
TRIAL = {
    "log": Field("str"),
    "hold_attitude_deg": Field(
        "array", shape=(2,), low=-80.0, high=80.0, unit="deg", optional=True
    ),
    "altitude": Field("float", low=-1e4, high=1e4, unit="m", optional=True),
    "target": Field("array", shape=(3,), low=-1e4, high=1e4, unit="m NED", optional=True),
    "seed": Field("int", low=0, optional=True),
    "note": Field("str", optional=True, default=""),
}


@dataclass(frozen=True)
class TrialEntry:
    name: str
    log: Path
    hold_attitude_deg: tuple[float, float] | None = None
    altitude: float | None = None  # m above home
    target: tuple[float, float, float] | None = None
    seed: int | None = None
    note: str = ""


@dataclass(frozen=True)
class Manifest:
    path: Path
    vehicle: str  # name or resolved path
    pipeline: Path | None
    companion: bool
    wall_normal: tuple[float, float, float]
    wall_point: tuple[float, float, float]
    mode: str
    before_contact: float
    after_contact: float
    trials: list[TrialEntry] = field(default_factory=list)


def load_manifest(folder_or_file: str | Path) -> Manifest:
    """Read and check ``manifest.toml`` (a folder holding one, or the file itself)."""
    path = Path(folder_or_file)
    if path.is_dir():
        path = path / "manifest.toml"
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ParamError(f"{path}: not UTF-8 text (byte {exc.start}): a manifest is TOML") from None
    except FileNotFoundError:
        raise ParamError(
            f"{path}: no manifest (crp gap needs manifest.toml beside the logs; see docs/gap.md)"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise ParamError(f"{path}: not valid TOML: {exc}") from None
    raw_trials = data.pop("trial", None)
    top, problems = validate(data, TOP, str(path))
    if not isinstance(raw_trials, list) or not raw_trials:
        problems.append(f"{path}: no [[trial]] entries (one per log)")
        raw_trials = []
    trials: list[TrialEntry] = []
    names: set[str] = set()
    for i, raw in enumerate(raw_trials):
        if not isinstance(raw, dict):
            problems.append(f"{path}: trial[{i}] is not a table")
            continue
        t, p = validate(raw, TRIAL, str(path), prefix=f"trial[{i}].")
        problems += p
        if p:
            continue
        log = (path.parent / t["log"]).resolve()
        if not log.exists():
            problems.append(f"{path}: trial[{i}].log: no such file {log}")
        name = Path(t["log"]).stem
        if name in names:
            problems.append(f"{path}: trial[{i}].log: a second log named {name!r}")
        names.add(name)
        trials.append(
            TrialEntry(
                name=name,
                log=log,
                hold_attitude_deg=tuple(t["hold_attitude_deg"])
                if t["hold_attitude_deg"] is not None
                else None,
                altitude=t["altitude"],
                target=tuple(t["target"]) if t["target"] is not None else None,
                seed=t["seed"],
                note=t["note"],
            )
        )
    if not problems:
        n = top["wall"]["normal"]
        if abs(math.sqrt(sum(x * x for x in n)) - 1.0) > 1e-3:
            problems.append(f"{path}: 'wall.normal' must be a unit vector, got {list(n)}")
        if top["setup"]["mode"] == "position":
            for i, t in enumerate(trials):
                if t.target is None and top["setup"]["target"] is None:
                    problems.append(
                        f"{path}: trial[{i}]: mode 'position' needs a target "
                        "(setup.target or trial.target, m NED)"
                    )
    if problems:
        raise ParamError("\n".join(problems))
    vehicle = top["vehicle"]
    if vehicle.endswith(".toml"):
        vehicle = str((path.parent / vehicle).resolve())
    s = top["setup"]
    default_target = tuple(s["target"]) if s["target"] is not None else None
    trials = [
        t
        if t.target is not None or default_target is None
        else TrialEntry(**{**t.__dict__, "target": default_target})
        for t in trials
    ]
    pipeline = (path.parent / top["pipeline"]).resolve() if top["pipeline"] else None
    return Manifest(
        path=path,
        vehicle=vehicle,
        pipeline=pipeline,
        companion=top["companion"],
        wall_normal=tuple(top["wall"]["normal"]),
        wall_point=tuple(top["wall"]["point"]),
        mode=s["mode"],
        before_contact=s["before_contact"],
        after_contact=s["after_contact"],
        trials=trials,
    )


def write_manifest(path: Path, m: dict, trials: list[dict]) -> Path:
    """Write a manifest from plain values (used by ``sitl.gap.synthetic``)."""

    def value(v) -> str:
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = ["# crp gap manifest (see sitl/gap/manifest.py)"]
    tables = {k: v for k, v in m.items() if isinstance(v, dict)}
    lines += [f"{k} = {value(v)}" for k, v in m.items() if not isinstance(v, dict)]
    for name, table in tables.items():
        lines += ["", f"[{name}]"] + [f"{k} = {value(v)}" for k, v in table.items()]
    for t in trials:
        lines += ["", "[[trial]]"] + [f"{k} = {value(v)}" for k, v in t.items()]
    path.write_text("\n".join(lines) + "\n")
    return path
