"""Thesis Chapter 4 beside ours: the Spiri and Navi experiments re-simulated by our model.

The experiment tables live in ``params/experiments/`` (Table 4–2 for Spiri, Appendix A for
Navi; their ``#`` header lines give the source and every reading decision). Each trial is
re-simulated from its initial conditions (ζ, Ẋ_C, ψ at first contact) as the thesis did:

* Navi (§4.2.3): attitude-controlled approach (§3.1.2), then from first contact Mellinger–Kumar
  position control towards a target inside the wall, at the initial Y, Z and heading;
* Spiri (§4.1.4): attitude control throughout, with the ESC safety power-off after the first
  contact (rotor speeds decaying to zero), and for comparison without it.

The thesis's recorded Spiri motor speeds are lost (the thesis shows them only in words), so the
power-off is modelled with two exponential time constants: the fore rotors, whose propellers
and bumpers strike the wall and stall, decay fast; the aft rotors run down slowly (see
:data:`SPIRI_SHUTOFF`).

Angles are in degrees only in the data files and the printed tables; inside, SI and the
NED/FRD frames of :mod:`sitl.scenario`.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sitl.paramfile import PARAMS_DIR

VEHICLES = ("navi", "spiri")
CATEGORIES = ("AB", "AS", "L", "TS", "TB")  # §3.4

# Position target depth (m into the wall) after first contact for Navi. §4.2.3 says the
# simulated target was as deep as the experimental one but gives no number; §4.2.2 only says
# "at, or into the wall". 0.8 m is the depth of our §4.2.2 flight preset (params/sitl/
# experiment.toml). δ_init and the first-contact duration hardly depend on it (≤ 1.2 mm, ≤ 3 ms
# between 0.5 and 0.8 m), but the category does: at 0.5 m the negative-ζ trials peak at
# ζ ≈ 25–29° within the classification window and come out L instead of the thesis's TS.
NAVI_TARGET_DEPTH = 0.8

# Spiri power-off (§4.1.4): exponential decay time constants (s) of the rotor speeds after first
# contact, per rotor j = 1..4 (starboard front, starboard rear, port rear, port front). The fore
# rotors (1, 4) are the ones whose bumpers hit the wall in every Table 4–2 trial (ψ ≤ 20°); their
# propellers stall, so they stop within about one first-contact duration. The aft rotors lose
# power too but keep spinning down until the crash. The thesis ties the toward-the-wall flips
# (TS, TB only) to thrust lost on the impacted motors (§4.1.5); equal time constants of 0.05 s
# on all four rotors flip six of the seven trials away from the wall instead (AB): the first
# impact pitches the vehicle away and nothing pitches it back. The two values are ours: the fore
# one a stall within tens of milliseconds, the aft one the shortest of 0.3, 0.4, 0.6, 0.8, 1 and 2 s
# that turns every trial toward the wall (0.6 s leaves S-2 level). Which of TS or TB results is
# sensitive to both values, so only the direction of the flip is a robust reproduction.
SPIRI_FORE_TAU = 0.05
SPIRI_AFT_TAU = 0.8
SPIRI_SHUTOFF = (SPIRI_FORE_TAU, SPIRI_AFT_TAU, SPIRI_AFT_TAU, SPIRI_FORE_TAU)

DURATION = 1.5  # s simulated per trial, as the Chapter 3 runs


@dataclass(frozen=True)
class Column:
    """One expected data-file column: ``kind`` is "id", "float", "category" or "text"."""

    kind: str
    low: float | None = None
    high: float | None = None
    optional: bool = False  # the cell may be empty (only text columns are)


_COMMON = {
    "trial": Column("id"),
    "zeta_deg": Column("float", -45.0, 45.0),
    "zeta_err_deg": Column("float", 0.0, 20.0),
    "speed_m_s": Column("float", 0.05, 5.0),
    "speed_err_m_s": Column("float", 0.0, 1.0),
    "psi_deg": Column("float", -45.0, 45.0),
    "psi_err_deg": Column("float", 0.0, 20.0),
    "exp_category": Column("category"),
    "sim_category": Column("category"),
    "correspondence_s": Column("float", 0.0, 5.0),
    "note": Column("text", optional=True),
}
SCHEMAS: dict[str, dict[str, Column]] = {
    "navi": _COMMON
    | {
        "exp_delta_init_m": Column("float", 0.0, 0.125),  # at most the bumper radius
        "exp_duration_s": Column("float", 0.0, 0.5),
        "sim_delta_init_m": Column("float", 0.0, 0.125),
        "sim_duration_s": Column("float", 0.0, 0.5),
    },
    "spiri": dict(_COMMON),
}
DATA_FILES = {
    "navi": PARAMS_DIR / "experiments" / "navi_appendix_a.csv",
    "spiri": PARAMS_DIR / "experiments" / "spiri_table_4_2.csv",
}
_TRIAL_ID = {"navi": re.compile(r"N-\d+"), "spiri": re.compile(r"S-\d+")}


def _check_vehicle(vehicle: str) -> str:
    if vehicle not in VEHICLES:
        raise ValueError(f"unknown vehicle {vehicle!r} for reconstruct (use 'navi' or 'spiri')")
    return vehicle


def load_experiments(vehicle: str, path: Path | str | None = None) -> list[dict[str, Any]]:
    """The trials of one vehicle's experiment table, validated.

    Lines starting with ``#`` are comments. Every problem found (missing or unknown column,
    empty, non-numeric or out-of-range cell, unknown category, bad or repeated trial id) is
    collected and raised as one ValueError naming the file, the line, the trial and the column.
    Floats are returned as read: degrees, m/s, m and s, as the column names say.
    """
    schema = SCHEMAS[_check_vehicle(vehicle)]
    path = Path(path) if path is not None else DATA_FILES[vehicle]
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the {vehicle} experiment table: {exc}") from exc
    numbered = [(i + 1, s) for i, s in enumerate(lines) if s.strip() and not s.startswith("#")]
    if not numbered:
        raise ValueError(f"{path}: no header line and no trials")
    header = [h.strip() for h in next(csv.reader([numbered[0][1]]))]
    missing = [c for c in schema if c not in header]
    unknown = [c for c in header if c not in schema]
    if missing or unknown or len(set(header)) != len(header):
        parts = []
        if missing:
            parts.append("missing column(s) " + ", ".join(missing))
        if unknown:
            parts.append("unknown column(s) " + ", ".join(unknown))
        if len(set(header)) != len(header):
            parts.append("repeated column name(s)")
        raise ValueError(f"{path}, line {numbered[0][0]} (header): " + "; ".join(parts))
    problems: list[str] = []
    rows: list[dict[str, Any]] = []
    seen: set[str] = set()
    # Each line is one record, parsed on its own, so that every message names the right line.
    for line_no, text in numbered[1:]:
        cells = next(csv.reader([text]))
        label = cells[0].strip() if cells else "?"
        where = f"{path}, line {line_no} (trial {label})"
        if len(cells) != len(header):
            problems.append(f"{where}: {len(cells)} cells, the header has {len(header)}")
            continue
        row: dict[str, Any] = {}
        for name, raw in zip(header, cells, strict=True):
            value, problem = _parse_cell(raw.strip(), schema[name], vehicle)
            if problem:
                problems.append(f"{where}, column {name}: {problem}")
            row[name] = value
        if row.get("trial") in seen:
            problems.append(f"{where}, column trial: repeated trial id")
        seen.add(row.get("trial"))
        rows.append(row)
    if not rows and not problems:
        problems.append(f"{path}: no trials")
    if problems:
        raise ValueError(f"invalid {vehicle} experiment table:\n  " + "\n  ".join(problems))
    return rows


def _parse_cell(raw: str, col: Column, vehicle: str) -> tuple[Any, str | None]:
    if raw == "":
        return (None, None) if col.optional else (None, "empty cell")
    if col.kind == "text":
        return raw, None
    if col.kind == "id":
        if not _TRIAL_ID[vehicle].fullmatch(raw):
            return raw, f"trial id {raw!r} is not of the form {_TRIAL_ID[vehicle].pattern}"
        return raw, None
    if col.kind == "category":
        if raw not in CATEGORIES:
            return raw, f"category {raw!r} is not one of {', '.join(CATEGORIES)}"
        return raw, None
    try:
        x = float(raw)
    except ValueError:
        return None, f"{raw!r} is not a number"
    if not math.isfinite(x):
        return None, f"{raw!r} is not a finite number"
    if (col.low is not None and x < col.low) or (col.high is not None and x > col.high):
        return x, f"{x:g} is outside [{col.low:g}, {col.high:g}]"
    return x, None


def scenario_for(vehicle: str, trial: dict[str, Any], shutoff: bool = True):
    """The CollisionScenario reconstructing one trial (§4.1.4, §4.2.3).

    ``shutoff`` applies to Spiri only: with the power-off of :data:`SPIRI_SHUTOFF` or without.
    """
    from sitl.scenario import CollisionScenario

    common = dict(
        zeta_deg=trial["zeta_deg"],
        speed=trial["speed_m_s"],
        psi_deg=trial["psi_deg"],
        duration=DURATION,
        # the tables give ζ as measured by (3.1) at first contact: the attitude with that
        # inclination at the trial's heading, whatever the approach's roll
        tilt_reading="normal_plane",
    )
    if _check_vehicle(vehicle) == "navi":
        # The target's Y, Z and heading are the vehicle's at first contact (run_trial's switch).
        return CollisionScenario(**common, after_contact="position", target_depth=NAVI_TARGET_DEPTH)
    return CollisionScenario(**common, rotor_shutoff=SPIRI_SHUTOFF if shutoff else None)


_VEHICLE_CACHE: dict = {}
_KEEP = (
    "category", "delta_init", "delta_init_pct_diameter", "first_contact_duration",
    "first_contact_bumpers", "zeta_at_contact_deg", "speed_at_contact", "zeta_max_deg",
    "zeta_min_deg", "crash", "crash_time", "n_contacts",
)  # fmt: skip


def _simulate(task: tuple[str, Any]) -> dict[str, Any]:
    """Worker: one trial's summary (the figures we compare), the vehicle loaded once per
    process."""
    from sitl.trial import run_trial
    from sitl.vehicle import load_vehicle

    vehicle_name, sc = task
    if vehicle_name not in _VEHICLE_CACHE:
        _VEHICLE_CACHE[vehicle_name] = load_vehicle(vehicle_name)
    s = run_trial(_VEHICLE_CACHE[vehicle_name], sc).summary
    return {k: s.get(k, math.nan) for k in _KEEP}


def reconstruct(
    vehicle: str,
    jobs: int | None = None,
    progress: bool = True,
    trials: Sequence[str] | None = None,
    path: Path | str | None = None,
    scheduler=None,
) -> list[dict[str, Any]]:
    """Re-simulate every trial of one vehicle's table (or only ``trials``, by id).

    One row per trial, keys prefixed ``exp_`` (the thesis's experiment), ``thesis_`` (the
    thesis's simulation), ``ours_`` (this model) and ``diff_`` (ours minus the named one).
    Lengths in m, durations in s, angles in degrees. Navi rows compare δ_init, first-contact
    duration and category; Spiri rows compare the category with and without the power-off.
    """
    from sitl.vehicle import load_vehicle

    data = load_experiments(vehicle, path)
    if trials is not None:
        wanted = list(trials)
        known = {t["trial"] for t in data}
        unknown = [t for t in wanted if t not in known]
        if unknown:
            raise ValueError(f"unknown {vehicle} trial(s) {', '.join(unknown)}")
        data = [t for t in data if t["trial"] in wanted]
    load_vehicle(vehicle)  # fail here, once, on a broken vehicle file
    variants = (True,) if vehicle == "navi" else (True, False)
    tasks = [(vehicle, scenario_for(vehicle, t, s)) for t in data for s in variants]
    from sitl.runner import Workers, run_map

    results = run_map(
        _simulate, tasks, f"reconstruct {vehicle}", Workers(jobs, scheduler), progress
    )
    rows = []
    for i, t in enumerate(data):
        res = results[i * len(variants) : (i + 1) * len(variants)]
        rows.append(_navi_row(t, res[0]) if vehicle == "navi" else _spiri_row(t, *res))
    return rows


def _given(t: dict[str, Any]) -> dict[str, Any]:
    return {
        "trial": t["trial"],
        "zeta_deg": t["zeta_deg"],
        "speed_m_s": t["speed_m_s"],
        "psi_deg": t["psi_deg"],
        "exp_category": t["exp_category"],
        "thesis_category": t["sim_category"],
    }


def _navi_row(t: dict[str, Any], s: dict[str, Any]) -> dict[str, Any]:
    d, dur = s["delta_init"], s["first_contact_duration"]
    return _given(t) | {
        "ours_category": s["category"],
        "exp_delta_init_m": t["exp_delta_init_m"],
        "thesis_delta_init_m": t["sim_delta_init_m"],
        "ours_delta_init_m": d,
        "ours_delta_init_pct": s["delta_init_pct_diameter"],
        "diff_delta_vs_thesis_m": d - t["sim_delta_init_m"],
        "diff_delta_vs_exp_m": d - t["exp_delta_init_m"],
        "exp_duration_s": t["exp_duration_s"],
        "thesis_duration_s": t["sim_duration_s"],
        "ours_duration_s": dur,
        "diff_duration_vs_thesis_s": dur - t["sim_duration_s"],
        "diff_duration_vs_exp_s": dur - t["exp_duration_s"],
        "ours_first_contact_bumpers": s["first_contact_bumpers"],
        "ours_zeta_at_contact_deg": s["zeta_at_contact_deg"],
        "ours_speed_at_contact_m_s": s["speed_at_contact"],
        "ours_zeta_max_deg": s["zeta_max_deg"],
        "ours_crash": s["crash"],
        "correspondence_s": t["correspondence_s"],
        "note": t["note"] or "",
    }


def _spiri_row(t: dict[str, Any], on: dict[str, Any], off: dict[str, Any]) -> dict[str, Any]:
    return _given(t) | {
        "ours_category_shutoff": on["category"],
        "ours_category_no_shutoff": off["category"],
        "ours_zeta_max_deg_shutoff": on["zeta_max_deg"],
        "ours_zeta_max_deg_no_shutoff": off["zeta_max_deg"],
        "ours_crash_shutoff": on["crash"],
        "ours_crash_no_shutoff": off["crash"],
        "ours_first_contact_bumpers": on["first_contact_bumpers"],
        "ours_delta_init_m": on["delta_init"],
        "ours_delta_init_pct": on["delta_init_pct_diameter"],
        "ours_duration_s": on["first_contact_duration"],
        "correspondence_s": t["correspondence_s"],
        "note": t["note"] or "",
    }


def _vehicle_of(rows: Sequence[dict]) -> str:
    if not rows:
        raise ValueError("no reconstruction rows")
    return "navi" if "ours_category" in rows[0] else "spiri"


def _stats(values: Iterable[float]) -> dict[str, float]:
    import numpy as np

    x = np.array([v for v in values if not math.isnan(v)], dtype=float)
    if x.size == 0:
        return {"mean": math.nan, "mean_abs": math.nan, "median_abs": math.nan, "max_abs": math.nan}
    return {
        "mean": float(x.mean()),
        "mean_abs": float(np.abs(x).mean()),
        "median_abs": float(np.median(np.abs(x))),
        "max_abs": float(np.abs(x).max()),
    }


def summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate agreement of one vehicle's rows.

    Navi: signed mean and mean/median/max absolute differences (m, s) of δ_init and first-contact
    duration, ours vs the thesis's simulation and vs experiment, beside the thesis's own
    simulation-minus-experiment means (§4.2.4 quotes +0.012 m and +0.032 s), Table 4–3-style set
    means, and category agreement counts. Spiri: category agreement with and without the
    power-off, and how many trials flip toward the wall (TS or TB) each way.
    """
    vehicle = _vehicle_of(rows)
    n = len(rows)
    if vehicle == "navi":
        out: dict[str, Any] = {"vehicle": "navi", "trials": n}
        for what, unit in (("delta", "m"), ("duration", "s")):
            key = "delta_init" if what == "delta" else "duration"
            out[f"{what}_ours_vs_thesis_{unit}"] = _stats(
                r[f"diff_{what}_vs_thesis_{unit}"] for r in rows
            )
            out[f"{what}_ours_vs_exp_{unit}"] = _stats(
                r[f"diff_{what}_vs_exp_{unit}"] for r in rows
            )
            out[f"{what}_thesis_vs_exp_{unit}"] = _stats(
                r[f"thesis_{key}_{unit}"] - r[f"exp_{key}_{unit}"] for r in rows
            )
        out["category_ours_eq_thesis"] = sum(
            r["ours_category"] == r["thesis_category"] for r in rows
        )
        out["category_ours_eq_exp"] = sum(r["ours_category"] == r["exp_category"] for r in rows)
        out["categories_ours"] = _counts(r["ours_category"] for r in rows)
        out["set_means"] = _set_means(rows)
        return out
    on = [r["ours_category_shutoff"] for r in rows]
    off = [r["ours_category_no_shutoff"] for r in rows]
    toward = ("TS", "TB")
    return {
        "vehicle": "spiri",
        "trials": n,
        "shutoff_time_constants_s": list(SPIRI_SHUTOFF),
        "shutoff_eq_thesis": sum(c == r["thesis_category"] for c, r in zip(on, rows, strict=True)),
        "shutoff_eq_exp": sum(c == r["exp_category"] for c, r in zip(on, rows, strict=True)),
        "no_shutoff_eq_thesis": sum(
            c == r["thesis_category"] for c, r in zip(off, rows, strict=True)
        ),
        "no_shutoff_eq_exp": sum(c == r["exp_category"] for c, r in zip(off, rows, strict=True)),
        "toward_thesis": sum(r["thesis_category"] in toward for r in rows),
        "toward_shutoff": sum(c in toward for c in on),
        "toward_no_shutoff": sum(c in toward for c in off),
        "categories_shutoff": _counts(on),
        "categories_no_shutoff": _counts(off),
    }


def _counts(cats: Iterable[str]) -> dict[str, int]:
    cats = list(cats)
    return {c: cats.count(c) for c in (*CATEGORIES, "none") if cats.count(c)}


def _set_means(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Means over Table 4–3's two trial sets, N-1..N-7 (ζ < 0) and N-8..N-22 (ζ > 0)."""
    sets = {"N-1..N-7": [], "N-8..N-22": []}
    for r in rows:
        k = int(r["trial"].split("-")[1])
        sets["N-1..N-7" if k <= 7 else "N-8..N-22"].append(r)
    keys = (
        "exp_delta_init_m", "thesis_delta_init_m", "ours_delta_init_m",
        "exp_duration_s", "thesis_duration_s", "ours_duration_s",
    )  # fmt: skip
    return {
        name: {k: sum(r[k] for r in rs) / len(rs) for k in keys} for name, rs in sets.items() if rs
    }


def _f(x: Any, digits: int = 4) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return "—" if math.isnan(x) else f"{x:.{digits}f}"
    return str(x)


def table(rows: Sequence[dict[str, Any]], vehicle: str) -> str:
    """A Markdown table of the rows: the thesis's experiment and simulation values, ours, and
    the differences. δ in mm and durations in ms for readability."""
    _check_vehicle(vehicle)
    if vehicle == "navi":
        head = (
            "| trial | ζ (°) | Ẋ_C (m/s) | ψ (°) | δ exp (mm) | δ thesis (mm) | δ ours (mm) | "
            "Δδ vs thesis (mm) | t₁ exp (ms) | t₁ thesis (ms) | t₁ ours (ms) | "
            "Δt₁ vs thesis (ms) | cat. exp / thesis / ours | bumpers |"
        )
        lines = [head, _rule(head)]
        for r in rows:
            mm = {k: 1e3 * r[k] for k in r if k.endswith("_m") and "delta" in k}
            ms = {k: 1e3 * r[k] for k in r if k.endswith("_s") and "duration" in k}
            lines.append(
                f"| {r['trial']} | {r['zeta_deg']:g} | {r['speed_m_s']:g} | {r['psi_deg']:g} | "
                f"{_f(mm['exp_delta_init_m'], 1)} | {_f(mm['thesis_delta_init_m'], 1)} | "
                f"{_f(mm['ours_delta_init_m'], 1)} | {_f(mm['diff_delta_vs_thesis_m'], 1)} | "
                f"{_f(ms['exp_duration_s'], 0)} | {_f(ms['thesis_duration_s'], 0)} | "
                f"{_f(ms['ours_duration_s'], 0)} | {_f(ms['diff_duration_vs_thesis_s'], 0)} | "
                f"{r['exp_category']} / {r['thesis_category']} / {r['ours_category']} | "
                f"{r['ours_first_contact_bumpers']} |"
            )
        return "\n".join(lines)
    head = (
        "| trial | ζ (°) | Ẋ_C (m/s) | ψ (°) | exp | thesis sim | ours, shut-off | "
        "ours, no shut-off | ζ max shut-off / no (°) | δ ours (mm) | t₁ ours (ms) | bumpers |"
    )
    lines = [head, _rule(head)]
    for r in rows:
        lines.append(
            f"| {r['trial']} | {r['zeta_deg']:g} | {r['speed_m_s']:g} | {r['psi_deg']:g} | "
            f"{r['exp_category']} | {r['thesis_category']} | {r['ours_category_shutoff']} | "
            f"{r['ours_category_no_shutoff']} | {_f(r['ours_zeta_max_deg_shutoff'], 0)} / "
            f"{_f(r['ours_zeta_max_deg_no_shutoff'], 0)} | "
            f"{_f(1e3 * r['ours_delta_init_m'], 1)} | {_f(1e3 * r['ours_duration_s'], 0)} | "
            f"{r['ours_first_contact_bumpers']} |"
        )
    return "\n".join(lines)


def _rule(head: str) -> str:
    return "|" + " --- |" * (head.count("|") - 1)


def format_summary(s: dict[str, Any]) -> str:
    """The summary as readable lines (mm and ms for Navi)."""
    if s["vehicle"] == "navi":
        lines = [f"Navi, {s['trials']} trials (Appendix A):"]
        for what, unit, scale, label in (
            ("delta", "m", 1e3, "δ_init (mm)"),
            ("duration", "s", 1e3, "first-contact duration (ms)"),
        ):
            for against in ("thesis", "exp"):
                st = s[f"{what}_ours_vs_{against}_{unit}"]
                name = "thesis simulation" if against == "thesis" else "experiment"
                lines.append(
                    f"  {label}, ours − {name}: mean {scale * st['mean']:+.1f}, "
                    f"mean |Δ| {scale * st['mean_abs']:.1f}, median |Δ| "
                    f"{scale * st['median_abs']:.1f}, max |Δ| {scale * st['max_abs']:.1f}"
                )
            st = s[f"{what}_thesis_vs_exp_{unit}"]
            lines.append(
                f"  {label}, thesis simulation − experiment: mean {scale * st['mean']:+.1f}, "
                f"mean |Δ| {scale * st['mean_abs']:.1f}"
            )
        lines.append(
            f"  category: ours = thesis simulation in {s['category_ours_eq_thesis']}/"
            f"{s['trials']}, ours = experiment in {s['category_ours_eq_exp']}/{s['trials']}; "
            f"ours {s['categories_ours']}"
        )
        for name, m in s["set_means"].items():
            lines.append(
                f"  {name} means: δ exp/thesis/ours {1e3 * m['exp_delta_init_m']:.1f}/"
                f"{1e3 * m['thesis_delta_init_m']:.1f}/{1e3 * m['ours_delta_init_m']:.1f} mm, "
                f"t₁ exp/thesis/ours {1e3 * m['exp_duration_s']:.0f}/"
                f"{1e3 * m['thesis_duration_s']:.0f}/{1e3 * m['ours_duration_s']:.0f} ms"
            )
        return "\n".join(lines)
    n = s["trials"]
    return "\n".join(
        [
            f"Spiri, {n} trials (Table 4–2), power-off time constants "
            f"{', '.join(f'{x:g}' for x in s['shutoff_time_constants_s'])} s (rotors 1–4):",
            f"  with shut-off:    = thesis simulation {s['shutoff_eq_thesis']}/{n}, "
            f"= experiment {s['shutoff_eq_exp']}/{n}, toward the wall {s['toward_shutoff']}/{n}"
            f" {s['categories_shutoff']}",
            f"  without shut-off: = thesis simulation {s['no_shutoff_eq_thesis']}/{n}, "
            f"= experiment {s['no_shutoff_eq_exp']}/{n}, toward the wall "
            f"{s['toward_no_shutoff']}/{n} {s['categories_no_shutoff']}",
            f"  thesis: toward the wall {s['toward_thesis']}/{n}",
        ]
    )


def _clean(v: Any) -> Any:
    return None if isinstance(v, float) and math.isnan(v) else v


def write_csv(results: dict[str, list[dict[str, Any]]], path: Path) -> Path:
    """All rows of all vehicles in one CSV, a ``vehicle`` column first; a vehicle's rows leave
    the other vehicle's columns empty."""
    from sitl.studies.tables import write_csv as write

    rows = [{"vehicle": v} | r for v, vrows in results.items() for r in vrows]
    return write(rows, path)


def write_json(results: dict[str, list[dict[str, Any]]], path: Path) -> Path:
    doc = {
        v: {
            "summary": summary(rows),
            "trials": [{k: _clean(x) for k, x in r.items()} for r in rows],
        }
        for v, rows in results.items()
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1, default=_clean))
    return path


def run(args) -> int:
    """``crp reconstruct``: print the tables and summaries, write CSV/JSON if asked."""
    choice = getattr(args, "vehicle", "both")
    if choice not in (*VEHICLES, "both"):
        raise ValueError(f"--vehicle must be navi, spiri or both, got {choice!r}")
    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    scheduler = getattr(args, "scheduler", None)
    vehicles = VEHICLES if choice == "both" else (choice,)
    results: dict[str, list[dict[str, Any]]] = {}
    for v in vehicles:
        rows = reconstruct(v, jobs=jobs, progress=not getattr(args, "quiet", False),
                           scheduler=scheduler)  # fmt: skip
        results[v] = rows
        title = "Navi, Appendix A" if v == "navi" else "Spiri, Table 4–2"
        print(f"\n## {title}\n")
        print(table(rows, v))
        print()
        print(format_summary(summary(rows)))
    written = []
    if getattr(args, "csv", None):
        written.append(write_csv(results, Path(args.csv)))
    if getattr(args, "json", None):
        written.append(write_json(results, Path(args.json)))
    for p in written:
        print(f"wrote {p}")
    return 0
