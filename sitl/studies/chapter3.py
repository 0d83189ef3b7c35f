"""Thesis Chapter 3 beside ours: every figure the README compares, computed from a fresh sweep.

``crp chapter3`` runs the Chapter 3 grid (``sitl.studies.sweep``), the four example runs of §3.5 and
the geometry check of §3.2, and prints a Markdown table: thesis value, ours, and how ours was
measured.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
from scipy.optimize import brentq

from sitl.physics.contact import bumper_geometry
from sitl.rotations import quat_from_euler, quat_rotate
from sitl.scenario import CollisionScenario, load_scenario
from sitl.studies.sweep import SweepSpec, run_sweep
from sitl.trial import run_trial
from sitl.vehicle import Vehicle, load_vehicle


def level_contact_inclination(vehicle: Vehicle, psi_deg: float) -> float:
    """ζ (deg) at which the deepest bumper point is level with the CM (§3.2)."""
    m = vehicle.model_arrays()

    def height(zeta_deg: float) -> float:
        q = quat_from_euler(*CollisionScenario(zeta_deg, 1.0, psi_deg).attitude())
        deepest = max(
            (
                bumper_geometry(m, j, (0.0, 0.0, 0.0), tuple(q), (-1.0, 0.0, 0.0), -1.0)
                for j in range(4)
            ),
            key=lambda g: g[0],
        )
        return float(quat_rotate(q, np.array(deepest[1]))[2])

    return brentq(height, -20.0, 40.0, xtol=1e-6)


def _index(rows):
    table = defaultdict(dict)
    for r in rows:
        if r.get("collided"):
            table[(r["psi_deg"], r["friction"] > 0.0, r["speed"])][r["zeta_deg"]] = r
    return table


def _flip_boundary(series: dict) -> float:
    """ζ (deg) where the first flip turns from away to toward the wall, by interpolation of
    ``flip_deg`` (ζ change from contact to the first ‖ω_xy‖ peak) over the ζ grid."""
    zetas = sorted(series)
    sign = [series[z]["flip_deg"] for z in zetas]
    for i in range(len(zetas) - 1):
        s0, s1 = sign[i], sign[i + 1]
        if s0 <= 0.0 < s1:
            return zetas[i] + (zetas[i + 1] - zetas[i]) * (-s0) / (s1 - s0)
    return math.nan


def _plateau_width(series: dict, frac: float = 0.95) -> float:
    """Width (deg) of the ζ range where δ_init is within ``frac`` of its maximum."""
    zetas = sorted(series)
    d = np.array([series[z]["delta_init"] for z in zetas])
    inside = np.array(zetas)[d >= frac * d.max()]
    return float(inside.max() - inside.min())


def run(args) -> int:
    """``crp chapter3``: print the table."""
    print(report(args.vehicle, jobs=args.jobs, progress=not args.quiet, scheduler=args.scheduler))
    return 0


def report(vehicle_name: str = "navi", jobs: int | None = None, progress: bool = True,
           scheduler=None) -> str:  # fmt: skip
    """The Markdown comparison table (runs ~700 trials)."""
    vehicle = load_vehicle(vehicle_name)
    spec = SweepSpec(vehicle=vehicle_name)
    rows = run_sweep(spec, jobs=jobs, progress=progress, scheduler=scheduler)
    t = _index(rows)
    top = max(spec.speeds)
    lines = [
        "| thesis (Chapter 3) | thesis value | ours | how ours is measured |",
        "| --- | --- | --- | --- |",
    ]

    def add(what, thesis, ours, how):
        lines.append(f"| {what} | {thesis} | {ours} | {how} |")

    z0 = level_contact_inclination(vehicle, 0.0)
    z45 = level_contact_inclination(vehicle, 45.0)
    add(
        "contact point level with the CM (§3.2)",
        "ζ = 8.4° (ψ = 0°), 9.2° (ψ = 45°)",
        f"ζ = {z0:.2f}° (ψ = 0°), {z45:.2f}° (ψ = 45°)",
        "closed-form contact point, root in ζ",
    )
    for psi in spec.psis:
        s = t[(psi, False, top)]
        z_peak = max(s, key=lambda z: s[z]["delta_init"])
        add(
            f"δ_init peak inclination, ψ = {psi:g}°, no friction (Fig. 3–1c,d)",
            "~9°",
            f"{z_peak:g}°",
            f"argmax over the ζ grid at {top:g} m/s",
        )
    for psi, n_b, thesis in ((0.0, "two bumpers", "20%, 53 N"), (45.0, "one bumper", "32%, 72 N")):
        s = t[(psi, True, top)]
        best = max(s.values(), key=lambda r: r["delta_init"])
        add(
            f"most direct contact at {top:g} m/s, ψ = {psi:g}° ({n_b})",
            thesis,
            f"{best['delta_init_pct_diameter']:.1f}%, {best['peak_normal_force_bumper']:.1f} N "
            f"(ζ = {best['zeta_deg']:g}°)",
            "largest δ_init over ζ, with friction; force per bumper",
        )
    for psi in spec.psis:
        w_f = _plateau_width(t[(psi, True, top)])
        w_n = _plateau_width(t[(psi, False, top)])
        add(
            f"friction widens the δ_init plateau, ψ = {psi:g}°",
            "plateau with friction, none without",
            f"{w_f:g}° with, {w_n:g}° without",
            f"ζ range within 95% of the peak at {top:g} m/s",
        )
    lower = total = 0
    for (psi, fric, speed), s in t.items():
        if not fric:
            continue
        other = t[(psi, False, speed)]
        for z, r in s.items():
            if z in other:
                total += 1
                lower += r["omega_xy_peak"] < other[z]["omega_xy_peak"]
    add(
        "‖ω_xy‖ peaks lower with friction (§3.3)",
        "all lower",
        f"{lower} of {total} lower",
        "same ζ, speed and ψ",
    )
    bounds = [_flip_boundary(t[(psi, False, speed)]) for psi in spec.psis for speed in spec.speeds]
    add(
        "flip direction changes (§3.4)",
        "ζ ≈ 9°: toward above, away below",
        f"ζ = {np.nanmedian(bounds):.1f}° (median; range {np.nanmin(bounds):.1f}° to "
        f"{np.nanmax(bounds):.1f}°)",
        "each speed, ψ and μ_C: ζ where the first flip turns from away to toward",
    )
    for preset, thesis in (
        ("fig3-4", "AB, crash at ~0.7 s, 0.5 m from the wall"),
        ("fig3-5", "TB, crash at ~1.3 s (after the 0.9 s window)"),
        ("fig3-6", "AB, crash"),
        ("fig3-7", "TB, crash 0.6 s before Fig. 3–5's (~0.7 s)"),
    ):
        _, sc, description = load_scenario(preset)
        s = run_trial(vehicle, sc).summary
        if s["crash"]:
            crash = f"crash at {s['crash_time']:.2f} s, {s['crash_distance']:.2f} m from the wall"
        elif not math.isnan(s["ground_time"]):
            crash = f"reaches the ground at {s['ground_time']:.2f} s (after the window)"
        else:
            crash = "no crash"
        add(description, thesis, f"{s['category']}, {crash}", f"`crp simulate --preset {preset}`")
    return "\n".join(lines)
