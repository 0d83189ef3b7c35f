"""Figures of Chapter 3: one trial's response (Figures 3-4 to 3-7) and the sweeps (3-1 to 3-3).

Every function draws on a bare :class:`matplotlib.figure.Figure` (no pyplot, so no GUI backend
and no global state), writes a PNG and returns its path, creating the folder if needed.

Frames: positions, velocities and forces are inertial NED (X towards the wall, Z down); body
rates are FRD. Angles are plotted in degrees, rates in rad/s, times in seconds after the first
contact.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from sitl.trial import TrialResult

CATEGORY_COLOURS = {
    "AB": "#08306b",  # away, big: dark blue
    "AS": "#6baed6",  # away, small: light blue
    "L": "#9e9e9e",  # level: grey
    "TS": "#fb6a4a",  # toward, small: light red
    "TB": "#99000d",  # toward, big: dark red
}
CATEGORY_NAMES = {
    "AB": "AB  away, big",
    "AS": "AS  away, small",
    "L": "L  level",
    "TS": "TS  toward, small",
    "TB": "TB  toward, big",
}
BUMPER_COLOURS = ("C0", "C1", "C2", "C3")
# Dashed for bumpers 3 and 4, so that the pairs hit together at ψ = 0 (1 and 4, 2 and 3) stay
# distinguishable when their curves coincide.
BUMPER_STYLES = ("-", "-", "--", "--")
CRASH_COLOUR = "m"
DPI = 110


def trial_title(result: TrialResult) -> str:
    """Two-line title: vehicle and scenario (ζ, Ẋ_C, ψ, μ_C), then category and crash."""
    s, sc = result.summary, result.scenario
    mu = s.get("friction", math.nan)
    head = (
        f"{result.vehicle}: ζ = {sc.zeta_deg:g}°, Ẋ_C = {sc.speed:g} m/s, "
        f"ψ = {sc.psi_deg:g}°, μ_C = {mu:g}"
    )
    if not s.get("collided", False):
        return head + "\nno contact with the wall"
    bumpers = ", ".join(s["first_contact_bumpers"])
    tail = f"category {s['category']}, first contact at bumper(s) {bumpers}"
    if s.get("crash"):
        tail += (
            f"; crash {s['crash_time']:.2f} s after first contact, "
            f"{s['crash_distance']:.2f} m from the wall"
        )
    else:
        tail += "; no crash"
    return f"{head}\n{tail}"


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _unwrapped_gaps(deg: np.ndarray) -> np.ndarray:
    """Angles (deg) with NaN where they wrap by ±360°, so a plot shows no vertical jumps."""
    out = np.array(deg, dtype=float)
    jumps = np.flatnonzero(np.abs(np.diff(out)) > 180.0) + 1
    out[jumps] = np.nan
    return out


def _mark_events(ax: Axes, contact_end: float, crash: float, ground: float) -> None:
    """Grey dashed lines bounding the first contact period (0 … contact_end), a solid magenta
    line at the crash and a dotted one where Z = 0 is reached without counting as a crash
    (times in s after first contact; NaN times are skipped)."""
    for t in (0.0, contact_end):
        if math.isfinite(t):
            ax.axvline(t, color="0.4", ls="--", lw=0.9)
    if math.isfinite(crash):
        ax.axvline(crash, color=CRASH_COLOUR, lw=1.3)
    if math.isfinite(ground):
        ax.axvline(ground, color=CRASH_COLOUR, lw=1.3, ls=":")


def plot_timeseries(result: TrialResult, path: str | Path) -> Path:
    """The full response of one trial, as in Figures 3-4 to 3-7.

    (a) normal force magnitude F_n (N) of each bumper that touched a wall, and the friction
    force summed over the bumpers, in NED components (N); (b) CM position (NED, m, with height
    −Z), Euler angles roll/pitch/yaw (deg), inclination ζ (deg) with the category bounds ±30°,
    ±60°, and body rates p, q, r with ‖ω_xy‖ (rad/s, FRD). Time is counted from the first
    contact (raw simulation time if there was none); dashed grey lines bound the first contact
    period, a solid magenta line marks the crash, a dotted one the first Z ≥ 0 of a vehicle that
    reaches the ground only after the crash window (it is not counted as a crash).
    """
    s = result.summary
    t0 = s.get("first_contact_time", math.nan)
    collided = math.isfinite(t0)
    t = result.t - t0 if collided else result.t
    contact_end = s.get("first_contact_duration", math.nan) if collided else math.nan
    crash = s.get("crash_time", math.nan) if s.get("crash") else math.nan
    # The crash counts only within CRASH_WINDOW of the first contact; the simulation has no
    # ground, so a vehicle may reach Z = 0 later and fall on through it.
    below = np.flatnonzero(result.position[:, 2] >= 0.0)
    ground = float(t[below[0]]) if below.size and not math.isfinite(crash) else math.nan

    fig = Figure(figsize=(11, 9), layout="constrained")
    fig.suptitle(trial_title(result), fontsize=11)
    sub_a, sub_b = fig.subfigures(2, 1, height_ratios=[1, 2])
    sub_a.suptitle("(a) contact forces", x=0.02, ha="left", fontsize=10)
    sub_b.suptitle("(b) vehicle states", x=0.02, ha="left", fontsize=10)
    ax_fn, ax_ff = sub_a.subplots(1, 2, sharex=True)
    (ax_pos, ax_eul), (ax_zeta, ax_rate) = sub_b.subplots(2, 2, sharex=True)

    touched = [j for j in range(4) if np.any(result.normal_force[:, j] > 0.0)]
    for j in touched:
        ax_fn.plot(
            t,
            result.normal_force[:, j],
            color=BUMPER_COLOURS[j],
            ls=BUMPER_STYLES[j],
            label=f"bumper {j + 1}",
        )
    if not touched:
        ax_fn.text(0.5, 0.5, "no contact", transform=ax_fn.transAxes, ha="center", va="center")
    ax_fn.set_ylabel("normal force ‖F_n‖ (N)")
    if collided:
        ax_fn.plot([], [], color="0.4", ls="--", lw=0.9, label="first contact")
    if math.isfinite(crash):
        ax_fn.plot([], [], color=CRASH_COLOUR, lw=1.3, label="crash")
    if math.isfinite(ground):
        ax_fn.plot([], [], color=CRASH_COLOUR, lw=1.3, ls=":", label="Z = 0, after crash window")
    if ax_fn.get_legend_handles_labels()[0]:
        ax_fn.legend(fontsize=8, loc="upper right")

    friction = result.friction.sum(axis=1)
    if np.any(friction != 0.0):
        for k, name in enumerate("XYZ"):
            ax_ff.plot(t, friction[:, k], label=f"{name} (NED)")
        ax_ff.legend(fontsize=8, loc="upper right")
    else:
        text = "no friction force" + (" (μ_C = 0)" if s.get("friction") == 0.0 else "")
        ax_ff.text(0.5, 0.5, text, transform=ax_ff.transAxes, ha="center", va="center")
    ax_ff.set_ylabel("friction force, all bumpers (N)")

    for k, name in enumerate("XYZ"):
        ax_pos.plot(t, result.position[:, k], label=f"{name} (NED)")
    ax_pos.plot(t, -result.position[:, 2], color="C2", ls=":", label="height −Z")
    ax_pos.axhline(result.scenario.wall_distance, color="0.2", lw=0.8, ls="-.", label="wall X = d")
    ax_pos.set_ylabel("position (m)")
    ax_pos.legend(fontsize=8, loc="center left", ncols=2)

    for k, name in enumerate(("roll φ", "pitch θ", "yaw ψ")):
        ax_eul.plot(t, _unwrapped_gaps(np.degrees(result.euler[:, k])), label=name)
    ax_eul.set_ylabel("Euler angles (deg)")
    ax_eul.legend(fontsize=8, loc="lower left")

    ax_zeta.plot(t, _unwrapped_gaps(np.degrees(result.zeta)), color="k")
    ax_zeta.set_ylabel("inclination ζ (deg)")
    for ax in (ax_eul, ax_zeta):  # at least ±35°: small angles look small, the L band shows
        lo, hi = ax.get_ylim()
        ax.set_ylim(min(lo, -35.0), max(hi, 35.0))
    for bound in (-60, -30, 30, 60):
        ax_zeta.axhline(bound, color="0.6", lw=0.7, ls=":")
    for ax in (ax_eul, ax_zeta):
        ax.yaxis.set_major_locator(MaxNLocator(nbins=7, steps=[1, 1.5, 3, 6, 10]))

    for k, name in enumerate("pqr"):
        ax_rate.plot(t, result.rates[:, k], lw=0.9, label=name)
    w_xy = np.hypot(result.rates[:, 0], result.rates[:, 1])
    ax_rate.plot(t, w_xy, color="k", lw=1.4, label="‖ω_xy‖")
    t_peak = s.get("omega_xy_peak_time", math.nan)
    if collided and math.isfinite(t_peak):
        ax_rate.plot(t_peak, s["omega_xy_peak"], "kv", ms=7, label="‖ω_xy‖ first peak")
    ax_rate.set_ylabel("body rates (rad/s)")
    ax_rate.legend(fontsize=8, loc="lower left", ncols=2)

    xlabel = "time after first contact (s)" if collided else "time (s), no contact"
    for ax in (ax_fn, ax_ff, ax_pos, ax_eul, ax_zeta, ax_rate):
        _mark_events(ax, contact_end, crash, ground)
        ax.set_xlim(t[0], t[-1] + 0.01 * (t[-1] - t[0]))  # a crash line at the end stays visible
        ax.grid(alpha=0.3)
    for ax in (ax_fn, ax_ff, ax_zeta, ax_rate):
        ax.set_xlabel(xlabel)
    return _save(fig, path)


def _value(row: dict, key: str) -> float:
    """A row's number, NaN if missing or None (rows without a collision lack most keys)."""
    v = row.get(key)
    return math.nan if v is None else float(v)


def _sweep_panels(rows: list[dict], title: str) -> tuple[Figure, list[tuple[Axes, list[dict]]]]:
    """The thesis grid: one column per heading ψ, one row per friction coefficient (with
    friction first, μ_C = 0 last), shared axes, panels lettered (a), (b), … row by row. Each
    panel is returned with its rows; a panel without trials says so."""
    if not rows:
        raise ValueError("no sweep rows to plot")
    psis = sorted({float(r["psi_deg"]) for r in rows})
    mus = sorted({float(r["friction"]) for r in rows}, reverse=True)
    fig = Figure(figsize=(1.5 + 4.6 * len(psis), 0.8 + 3.6 * len(mus)), layout="constrained")
    vehicles = ", ".join(sorted({str(r.get("vehicle", "?")) for r in rows}))
    fig.suptitle(f"{title} ({vehicles})", fontsize=11)
    axes = fig.subplots(len(mus), len(psis), sharex=True, sharey=True, squeeze=False)
    panels = []
    for i, mu in enumerate(mus):
        for j, psi in enumerate(psis):
            ax = axes[i, j]
            letter = chr(ord("a") + i * len(psis) + j)
            friction = f"μ_C = {mu:g}" if mu > 0.0 else "no friction (μ_C = 0)"
            ax.set_title(f"({letter}) ψ = {psi:g}°, {friction}", fontsize=10)
            ax.grid(alpha=0.3)
            here = [r for r in rows if float(r["psi_deg"]) == psi and float(r["friction"]) == mu]
            if not here:
                ax.text(0.5, 0.5, "no trials", transform=ax.transAxes, ha="center", va="center")
            panels.append((ax, here))
    for ax in axes[-1]:
        ax.set_xlabel("initial inclination ζ (deg)")
    return fig, panels


def _speed_colours(rows: Iterable[dict]) -> dict[float, tuple]:
    """A viridis colour per distinct incoming speed, slow dark to fast yellow-green."""
    speeds = sorted({float(r["speed"]) for r in rows})
    cmap = colormaps["viridis"]
    return {v: cmap(0.9 * k / max(len(speeds) - 1, 1)) for k, v in enumerate(speeds)}


def _plot_curves(
    rows: list[dict], path: str | Path, key: str, scale: float, ylabel: str, title: str
) -> Path:
    """One curve of ``row[key] * scale`` against ζ per incoming speed, in the thesis grid."""
    fig, panels = _sweep_panels(rows, title)
    colours = _speed_colours(rows)
    for ax, here in panels:
        for speed, colour in colours.items():
            pts = sorted(
                (float(r["zeta_deg"]), _value(r, key) * scale)
                for r in here
                if float(r["speed"]) == speed and r.get("collided")
            )
            if pts:
                z, y = zip(*pts, strict=True)
                ax.plot(z, y, "o-", color=colour, ms=3.5, lw=1.3)
    for ax, _ in panels:
        if ax.get_subplotspec().is_first_col():
            ax.set_ylabel(ylabel)
    handles = [
        Line2D([], [], color=c, marker="o", ms=3.5, label=f"{v:g}") for v, c in colours.items()
    ]
    fig.legend(handles=handles, title="Ẋ_C (m/s)", loc="outside right center", fontsize=9)
    return _save(fig, path)


def plot_deflection(rows: list[dict], path: str | Path) -> Path:
    """Figure 3-1: peak bumper deflection of the first contact δ_init (mm) against the initial
    inclination ζ (deg), one curve per incoming speed Ẋ_C, per heading ψ and friction."""
    return _plot_curves(
        rows, path, "delta_init", 1000.0, "δ_init (mm)", "Peak deflection during first contact"
    )


def plot_omega_peak(rows: list[dict], path: str | Path) -> Path:
    """Figure 3-2: first peak of ‖ω_xy‖ = ‖(p, q)‖ after the first contact (rad/s) against the
    initial inclination ζ (deg), one curve per incoming speed Ẋ_C, per heading ψ and friction."""
    return _plot_curves(
        rows,
        path,
        "omega_xy_peak",
        1.0,
        "‖ω_xy‖_PEAK (rad/s)",
        "First peak of ‖ω_xy‖ after first contact",
    )


def plot_categories(rows: list[dict], path: str | Path) -> Path:
    """Figure 3-3: response category of every trial on the (ζ, Ẋ_C) grid, per heading ψ and
    friction. Flips away from the wall are blue (AB dark, AS light), level grey, flips toward
    the wall red (TS light, TB dark); a white × marks a crash, a hollow square a trial that
    never touched the wall."""
    fig, panels = _sweep_panels(rows, "General collision response")
    seen: set[str] = set()
    crashed = False
    for ax, here in panels:
        for r in here:
            z, v = float(r["zeta_deg"]), float(r["speed"])
            cat = r.get("category", "none") if r.get("collided") else "none"
            seen.add(cat)
            if cat in CATEGORY_COLOURS:
                ax.scatter(z, v, s=110, marker="s", color=CATEGORY_COLOURS[cat], edgecolor="w")
            else:
                ax.scatter(z, v, s=110, marker="s", facecolor="none", edgecolor="0.5")
            if r.get("collided") and r.get("crash"):
                crashed = True
                ax.scatter(z, v, s=60, marker="X", facecolor="w", edgecolor="k", linewidths=0.8)
        ax.set_yticks(sorted({float(r["speed"]) for r in rows}))
    for ax, _ in panels:
        if ax.get_subplotspec().is_first_col():
            ax.set_ylabel("incoming speed Ẋ_C (m/s)")
    handles = [
        Line2D([], [], ls="", marker="s", ms=9, color=c, label=CATEGORY_NAMES[k])
        for k, c in CATEGORY_COLOURS.items()
        if k in seen
    ]
    if "none" in seen:
        handles.append(
            Line2D([], [], ls="", marker="s", ms=9, mfc="none", mec="0.5", label="no contact")
        )
    if crashed:
        handles.append(
            Line2D([], [], ls="", marker="X", ms=8, mfc="w", mec="k", mew=0.8, label="crash")
        )
    fig.legend(handles=handles, title="response", loc="outside right center", fontsize=9)
    return _save(fig, path)
