"""Implementations of ``crp simulate`` and ``crp sweep`` (their arguments: :mod:`sitl.cli`)."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from sitl.scenario import CollisionScenario, load_scenario
from sitl.trial import run_trial
from sitl.vehicle import load_vehicle

# The Chapter 3 grid is 700 trials; a grid this large is a typo (a step of 1e-9 once asked for
# 447 GiB), refused before anything is allocated
MAX_SWEEP_TRIALS = 1_000_000


def _fmt(v) -> str:
    if isinstance(v, float):
        return "—" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def _print_summary(summary: dict, title: str) -> None:
    print(title)
    units = {
        "first_contact_time": "s", "first_contact_duration": "s", "delta_init": "m",
        "delta_init_pct_diameter": "% of bumper diameter", "peak_normal_force_bumper": "N",
        "peak_normal_force_total": "N", "omega_xy_peak": "rad/s", "omega_xy_peak_time": "s",
        "zeta_at_contact_deg": "deg", "speed_at_contact": "m/s", "zeta_min_deg": "deg",
        "zeta_max_deg": "deg", "crash_time": "s after first contact", "crash_distance": "m",
        "psi_deg": "deg", "zeta_deg": "deg", "speed": "m/s",
    }  # fmt: skip
    width = max(len(k) for k in summary)
    for k, v in summary.items():
        print(f"  {k:<{width}}  {_fmt(v)} {units.get(k, '')}".rstrip())


def sitl(args) -> int:
    """``crp sitl``: the server (``sitl.server.cli``), with ``--model`` loaded here, above the
    server's layer, and refused before anything is served."""
    from sitl.gap.model import load_for_command
    from sitl.server.cli import run

    model, _ = load_for_command(getattr(args, "model", None), args.vehicle)
    return run(args, model)


def simulate(args) -> int:
    from sitl.gap.model import load_for_command

    # a calibrated model flies its own vehicle file (--vehicle, if given, must be that one)
    model, model_vehicle = load_for_command(getattr(args, "model", None), args.vehicle)
    vehicle_name, sc, description = "navi", None, ""
    if args.preset:
        vehicle_name, sc, description = load_scenario(args.preset)
    if model_vehicle:
        vehicle_name = model_vehicle
    overrides = {
        "zeta_deg": args.zeta,
        "speed": args.speed,
        "psi_deg": args.psi,
        "friction": args.friction,
        "duration": args.duration,
        "after_contact": args.after_contact,
    }
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if args.rotor_shutoff is not None:
        if not args.rotor_shutoff > 0.0:
            raise ValueError(
                f"--rotor-shutoff must be a positive time constant, got {args.rotor_shutoff}"
            )
        overrides["rotor_shutoff"] = (args.rotor_shutoff,) * 4
    if sc is None:
        missing = [f for f in ("zeta_deg", "speed") if f not in overrides]
        if missing:
            raise ValueError("give --preset, or at least --zeta and --speed")
        sc = CollisionScenario(**overrides)
    else:
        sc = replace(sc, **overrides)
    vehicle = load_vehicle(vehicle_name)
    if not 0.0 < args.record_dt <= 0.005:
        raise ValueError(f"--record-dt must be within (0, 0.005] s, got {args.record_dt}")
    effects = []
    if model is not None:
        from sitl.simulator import Wall

        change = model.change([Wall.thesis(sc.wall_distance)], vehicle)
        vehicle, effects = change.vehicle, change.effects
        print(f"crp simulate: model {model.describe()}", file=sys.stderr)
    result = run_trial(vehicle, sc, record_dt=args.record_dt, effects=effects)
    out = Path(args.out)
    mu = vehicle.mu_c if sc.friction is None else sc.friction
    stem = (
        Path(args.preset).stem
        if args.preset
        else f"{vehicle.name}_z{sc.zeta_deg:g}_v{sc.speed:g}_psi{sc.psi_deg:g}_mu{mu:g}"
    )
    written = []
    if not args.no_plot:
        from sitl.studies.plots import plot_timeseries

        written.append(plot_timeseries(result, out / f"{stem}.png"))
    if args.animate:
        from sitl.studies.animate import animate

        written.append(animate(result, vehicle, out / f"{stem}.gif"))
    if args.json:
        print(
            json.dumps(
                {
                    k: (None if isinstance(v, float) and math.isnan(v) else v)
                    for k, v in result.summary.items()
                },
                indent=1,
            )
        )
    else:
        title = (
            description
            or f"{vehicle.name}: ζ = {sc.zeta_deg:g}°, Ẋ_C = {sc.speed:g} m/s, ψ = {sc.psi_deg:g}°"
        )
        _print_summary(result.summary, title)
    for p in written:
        print(f"wrote {p}")
    return 0


def sweep(args) -> int:
    from sitl.studies.sweep import THESIS_SPEEDS, SweepSpec, run_sweep, write_csv, write_json

    lo, hi, step = args.zeta_min, args.zeta_max, args.zeta_step
    if lo > hi:
        raise ValueError(f"the ζ grid needs --zeta-min <= --zeta-max, got {lo:g} > {hi:g}")
    speeds = tuple(args.speeds) if args.speeds else THESIS_SPEEDS
    bad = [v for v in (*speeds, *args.psi) if not math.isfinite(v)]
    if bad or any(v <= 0 for v in speeds):
        given = bad or speeds
        raise ValueError(f"--speeds must be finite and > 0 m/s and --psi finite, got {given}")
    frictions = {"both": (None, 0.0), "on": (None,), "off": (0.0,)}[args.friction]
    count = (math.floor((hi - lo) / step + 1e-9) + 1) * len(speeds) * len(args.psi) * len(frictions)
    if count > MAX_SWEEP_TRIALS:
        raise ValueError(f"the grid has {count:,} trials (ζ {lo:g}..{hi:g} step {step:g} × "
                         f"{len(speeds)} speeds × {len(args.psi)} headings × {len(frictions)} "
                         f"friction settings); at most {MAX_SWEEP_TRIALS:,}: take a larger "
                         "--zeta-step")  # fmt: skip
    zetas = tuple(float(z) for z in np.arange(lo, hi + 1e-9, step))
    spec = SweepSpec(
        vehicle=args.vehicle,
        psis=tuple(args.psi),
        speeds=speeds,
        zetas=zetas,
        frictions=frictions,
        duration=args.duration,
    )
    rows = run_sweep(spec, jobs=args.jobs, progress=not args.quiet, scheduler=args.scheduler)
    out = Path(args.out)
    written = [write_csv(rows, out / "sweep.csv")]
    if args.json:
        written.append(write_json(rows, spec, out / "sweep.json"))
    if not args.no_plots:
        from sitl.studies.plots import plot_categories, plot_deflection, plot_omega_peak

        written.append(plot_deflection(rows, out / "fig3-1_deflection.png"))
        written.append(plot_omega_peak(rows, out / "fig3-2_omega_peak.png"))
        written.append(plot_categories(rows, out / "fig3-3_categories.png"))
    collided = [r for r in rows if r.get("collided")]
    print(
        f"{len(rows)} trials, {len(collided)} collided, "
        f"{sum(bool(r.get('crash')) for r in collided)} crashed"
    )
    for cat in ("AB", "AS", "L", "TS", "TB"):
        print(f"  {cat}: {sum(r.get('category') == cat for r in collided)}")
    for p in written:
        print(f"wrote {p}")
    return 0
