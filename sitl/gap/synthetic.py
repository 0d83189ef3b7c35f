"""Simulated "flight" logs with a withheld effect: the data the diagnosis is tested on.

Each trial flies the SITL with the onboard process's core into the thesis wall in altitude mode
holding an attitude (§3.1.2), from a quarter of a second away, with Navi's sensor noise (Q_acc
of §5.2), one library effect (or a user's ``sitl.effects.Effect``) switched on, and records a
tlog as a real vehicle's companion would. The autopilot flies on its estimate, which starts off
the true state by a draw of the estimator's settled error (``sitl.gap.resim.start_error`` of
the trial's seed), as a vehicle's that has flown before the log's start is. Speeds,
inclinations ζ and headings ψ are drawn from ``seed``; trial i's IMU noise seed is
``seed + 1 + i``; both are written into the manifest, which is all (with the tlogs) that the
diagnosis is given. ``crp study synthetic-logs`` writes a folder to try ``crp gap`` on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

APPROACH_TIME = 0.25  # s from the start to first contact, at the trial's speed
AFTER_CONTACT = 0.95  # s recorded after it
WALL_DISTANCE = 1.5  # m, the thesis wall X = 1.5 (normal −X)


# Withheld strengths per library effect: physically plausible, visible above Navi's sensor
# noise in these trials, and off the library's grid points (except where a parameter is
# discrete). The first of each is what tests/test_gap_logs.py withholds; benchmarks/bench_gap.py
# runs all of them.
WITHHELD: dict[str, list[dict[str, float]]] = {
    "rotor-shutoff": [{"rate": 6.0}, {"rate": 12.0}],
    "contact-thrust-loss": [{"fraction": 0.6, "recovery": 120.0}, {"fraction": 0.7}],
    "wall-effect": [{"coefficient": 0.15}, {"coefficient": -0.25}],
    "rotor-drag": [{"coefficient": 0.05}, {"coefficient": 0.03}],
    "airframe-drag": [{"cd_area": 0.15}, {"cd_area": 0.06}],
    "transverse-compliance": [{"compliance": 1.0}, {"compliance": 0.5}],
    "contact-stiffness": [{"k_scale": 2.0, "n_scale": 1.0}, {"k_scale": 0.5, "n_scale": 1.0}],
    "contact-restitution": [{"e": 0.6}, {"e": 0.4}],
    "wall-friction": [{"mu_c": 0.05}, {"mu_c": 0.75}],
    "motor-dynamics": [
        {"time_constant": 0.04, "latency": 15.0},
        {"time_constant": 0.0, "latency": 30.0},
    ],
    # the real IMU at the CM, r_S of §5.5.1 forgotten: (−19, ·, +48) mm off
    "imu-position": [{"dx": -19.0, "dy": 12.0, "dz": 48.0}, {"dx": 30.0, "dz": -25.0}],
    "imu-misalignment": [{"roll": 3.0, "pitch": -3.0}, {"roll": 0.0, "pitch": 2.5}],
    "imu-latency": [{"latency": 25.0}, {"latency": 10.0}],
    "mass-properties": [{"cm_x": 12.0, "cm_z": 25.0}, {"mass": 1.15, "inertia": 1.3}],
    "rotor-spread": [{"roll": 6.0, "diagonal": -4.0}],
    "gyro-scale": [{"x": 8.0, "y": 8.0, "z": 8.0}, {"x": 0.0, "y": -5.0, "z": 0.0}],
    "accel-scale": [{"x": 10.0, "y": 0.0, "z": -4.0}],
    "gyro-bias": [{"x": 0.0, "y": 2.0, "z": -1.0}],
    "accel-bias": [{"x": 0.4, "y": -0.3, "z": 0.0}],
    "attitude-estimate": [
        {"lag": 40.0, "heading_error": 4.0},
        {"lag": 0.0, "heading_error": -5.0},
        {"lag": 40.0, "heading_error": 0.0},
    ],
}


@dataclass(frozen=True)
class SyntheticTrial:
    name: str
    speed: float  # m/s towards the wall at the start
    zeta_deg: float
    psi_deg: float
    seed: int  # IMU noise


ZETA_RANGE = (-6.0, 18.0)  # deg


def draw(n: int, seed: int, zeta_range: tuple[float, float] = ZETA_RANGE) -> list[SyntheticTrial]:
    """n trials over speed 1.2–2.6 m/s, ζ in ``zeta_range`` (deg), ψ −30…30° (a Latin
    hypercube, so that even 8 trials cover each range), from ``seed``."""
    rng = np.random.default_rng(seed)
    cols = []
    for lo, hi in ((1.2, 2.6), zeta_range, (-30.0, 30.0)):
        u = (rng.permutation(n) + rng.uniform(size=n)) / n
        cols.append(lo + (hi - lo) * u)
    return [
        SyntheticTrial(
            f"t{i + 1:02d}",
            round(float(cols[0][i]), 3),
            round(float(cols[1][i]), 2),
            round(float(cols[2][i]), 2),
            seed + 1 + i,
        )
        for i in range(n)
    ]


def _scenario(t: SyntheticTrial):
    from sitl.scenario import CollisionScenario

    return CollisionScenario(
        zeta_deg=t.zeta_deg,
        speed=t.speed,
        psi_deg=t.psi_deg,
        wall_distance=WALL_DISTANCE,
        gap=t.speed * APPROACH_TIME,
        duration=APPROACH_TIME + AFTER_CONTACT,
    )


def hold_of(t: SyntheticTrial) -> tuple[float, float]:
    """The roll and pitch (deg) a trial holds into the wall (the attitude of §3.1.2 that meets
    it at ζ with heading ψ)."""
    roll, pitch, _ = _scenario(t).attitude()
    return round(math.degrees(roll), 6), round(math.degrees(pitch), 6)


def generate(
    out: str | Path,
    effect: tuple[str, dict] | None = None,
    n: int = 8,
    seed: int = 1,
    vehicle: str = "navi",
    noise: bool = True,
    effects: list | None = None,
    jobs: int | None = None,
    zeta_range: tuple[float, float] = ZETA_RANGE,
    scheduler=None,
    progress: bool = False,
    noise_scale: tuple[float, float] = (1.0, 1.0),
    trials: list[SyntheticTrial] | None = None,
) -> Path:
    """Write ``n`` trial tlogs and ``manifest.toml`` into ``out``; returns the folder.

    ``effect``: a library candidate and its values, e.g. ``("rotor-drag", {"coefficient":
    0.05})``; ``effects``: extra ``sitl.effects.Effect`` factories (callables of no argument,
    so that each trial gets fresh state), e.g. an effect not in the library. ``noise_scale``:
    the IMU's accelerometer and gyroscope noise σ as factors on the vehicle file's (a real
    sensor noisier or quieter than its file; the manifest still names the file). ``trials``:
    these conditions instead of ``n`` drawn from ``seed`` (``crp gap plan``'s proposals).
    """
    from sitl.gap.manifest import write_manifest
    from sitl.runner import Workers, run_map

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    trials = list(trials) if trials is not None else draw(n, seed, zeta_range)
    scale = tuple(float(x) for x in noise_scale)
    tasks = [(t, effect, vehicle, noise, effects, str(out), scale) for t in trials]
    # user factories need not pickle: they run in this process
    workers = Workers(jobs=1) if effects else Workers(jobs, scheduler)
    rows = run_map(_fly, tasks, "synthetic trials", workers, progress)
    note = "no effect" if effect is None else f"{effect[0]} {effect[1]}"
    if effects:
        note += " + user effects"
    if scale != (1.0, 1.0):
        note += f"; IMU noise {scale[0]:g}× (accelerometer), {scale[1]:g}× (gyroscope) the file's"
    write_manifest(
        out / "manifest.toml",
        {
            "vehicle": vehicle,
            "companion": True,
            "wall": {"normal": [-1.0, 0.0, 0.0], "point": [WALL_DISTANCE, 0.0, 0.0]},
            "setup": {"mode": "attitude", "before_contact": 0.5, "after_contact": 0.8},
        },
        [
            {
                "log": f"{t.name}.tlog",
                "hold_attitude_deg": list(r["hold"]),
                "altitude": r["altitude"],
                "seed": t.seed,
                "note": f"synthetic (seed {seed}, zeta range {list(zeta_range)}): speed "
                f"{t.speed} m/s, zeta {t.zeta_deg} deg, psi {t.psi_deg} deg; withheld: {note}",
            }
            for t, r in zip(trials, rows, strict=True)
        ],
    )
    return out


def _fly(task) -> dict:
    from sitl.control.gains import load_controllers
    from sitl.gap.candidates import Context, apply
    from sitl.gap.model import with_noise
    from sitl.gap.resim import start_error
    from sitl.server.sitl_scenario import SitlScenario
    from sitl.simulator import Wall
    from sitl.studies.flight import fly
    from sitl.vehicle import load_vehicle

    t, effect, vehicle_name, noise, factories, out, scale = task
    sc = _scenario(t)
    sitl_sc = SitlScenario(
        kind="collision",
        vehicle=vehicle_name,
        wall_distance=WALL_DISTANCE,
        description=t.name,
        collision=sc,
    )
    vehicle = with_noise(load_vehicle(vehicle_name), *scale)
    change = apply(Context(vehicle, (Wall.thesis(WALL_DISTANCE),)), [effect] if effect else [])
    effects = change.effects + [make() for make in factories or ()]
    # the vehicle has flown before the scenario's start: with noisy sensing its estimate is off
    # the truth by the filter's settled error there (drawn from the trial's seed), as a real
    # log's is wherever its re-simulation starts; with exact sensing it is not
    error = start_error(t.seed) if noise else None
    fly(
        sitl_sc,
        APPROACH_TIME + AFTER_CONTACT,
        companion="inprocess",
        seed=t.seed,
        noise=noise,
        # a real autopilot flies on its estimate, not the truth: from noisy sensors, or (noise
        # off) from exact ones, through which an effect on the IMU still reaches the loop
        estimate=True,
        estimate_error=error,
        tlog=str(Path(out) / f"{t.name}.tlog"),
        vehicle=change.vehicle,
        effects=effects,
    )
    return {
        "hold": hold_of(t),
        "altitude": load_controllers().altitude_setpoint,
    }


def run_cli(args) -> int:
    """``crp study synthetic-logs``: a data set whose answer is known, for ``crp gap``."""
    from sitl.gap.candidates import LIBRARY

    effect = None
    if args.effect:
        if args.effect not in LIBRARY:
            raise ValueError(f"--effect {args.effect!r} is not a library effect; choose from "
                             f"{', '.join(sorted(LIBRARY))} (crp gap effects)")  # fmt: skip
        known = {p.name for p in LIBRARY[args.effect].parameters}
        values = {}
        for kv in args.value:
            k, eq, x = kv.partition("=")
            if not eq or k not in known:
                raise ValueError(f"--value {kv!r}: expected NAME=X with NAME one of "
                                 f"{', '.join(sorted(known))}")  # fmt: skip
            try:
                values[k] = float(x)
            except ValueError:
                raise ValueError(f"--value {kv!r}: {x!r} is not a number") from None
        effect = (args.effect, values)
    elif args.value:
        raise ValueError("--value needs --effect")
    scale = getattr(args, "imu_noise", None) or (1.0, 1.0)
    if len(scale) != 2 or not all(0.01 <= x <= 100.0 for x in scale):
        raise ValueError(f"--imu-noise {','.join(f'{x:g}' for x in scale)}: expected two "
                         "factors ACCEL,GYRO in [0.01, 100]")  # fmt: skip
    path = generate(args.out, effect, args.trials, args.seed, noise=not args.no_noise,
                    jobs=args.jobs, scheduler=args.scheduler, progress=True,
                    noise_scale=tuple(scale))  # fmt: skip
    print(f"wrote {args.trials} trials and {path / 'manifest.toml'}")
    return 0
