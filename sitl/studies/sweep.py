"""The Chapter 3 study: collisions over a grid of ζ, Ẋ_C, ψ and friction, in parallel.

Each trial is independent and deterministic (perfect sensing, no random draws), so the grid
is split across worker processes (or a Dask cluster) by :mod:`sitl.runner`; results come back in
grid order whatever the completion order.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sitl.runner import Workers, run_map
from sitl.scenario import CollisionScenario
from sitl.studies import tables
from sitl.trial import run_trial
from sitl.vehicle import load_vehicle

# Seven speeds, 0.5 to 2.5 m/s (§3.1.3). The text names 1.75, 2.00, 2.25 and 2.50 m/s among
# them (§3.4) and 0.5 m/s as the lowest; 1.0 and 1.5 m/s complete the seven.
THESIS_SPEEDS = (0.5, 1.0, 1.5, 1.75, 2.0, 2.25, 2.5)
THESIS_ZETAS = tuple(float(z) for z in np.arange(-30.0, 30.0 + 1e-9, 2.5))

COLUMNS = (
    "vehicle", "psi_deg", "speed", "zeta_deg", "friction", "collided", "category", "crash",
    "crash_time", "crash_distance", "first_contact_time", "first_contact_bumpers",
    "first_contact_duration", "delta_init", "delta_init_pct_diameter",
    "peak_normal_force_bumper", "peak_normal_force_total", "omega_xy_peak",
    "omega_xy_peak_time", "flip_deg", "zeta_at_contact_deg", "speed_at_contact", "zeta_min_deg",
    "zeta_max_deg", "n_contacts", "ground_time",
)  # fmt: skip


@dataclass(frozen=True)
class SweepSpec:
    vehicle: str = "navi"
    psis: tuple[float, ...] = (0.0, 45.0)
    speeds: tuple[float, ...] = THESIS_SPEEDS
    zetas: tuple[float, ...] = THESIS_ZETAS
    frictions: tuple[float | None, ...] = (None, 0.0)  # None: the vehicle's μ_C
    duration: float = 1.5

    def scenarios(self) -> list[CollisionScenario]:
        return [
            CollisionScenario(zeta_deg=z, speed=s, psi_deg=p, friction=f, duration=self.duration)
            for f in self.frictions
            for p in self.psis
            for s in self.speeds
            for z in self.zetas
        ]


_VEHICLES: dict = {}


def _run_one(args) -> dict:
    vehicle_name, sc = args
    if vehicle_name not in _VEHICLES:  # one load (and kernel compile) per worker process
        _VEHICLES[vehicle_name] = load_vehicle(vehicle_name)
    return run_trial(_VEHICLES[vehicle_name], sc).summary


def run_sweep(spec: SweepSpec, jobs: int | None = None, progress: bool = True,
              scheduler=None) -> list[dict]:  # fmt: skip
    """Run every scenario of ``spec``; one summary dict per trial, in grid order, on ``jobs``
    local processes or the Dask cluster at ``scheduler`` (:mod:`sitl.runner`)."""
    load_vehicle(spec.vehicle)  # fail here, once, on a bad vehicle name or file
    tasks = [(spec.vehicle, sc) for sc in spec.scenarios()]
    return run_map(_run_one, tasks, f"sweep {spec.vehicle}", Workers(jobs, scheduler), progress)


def write_csv(rows: Iterable[dict], path: Path) -> Path:
    return tables.write_csv(rows, path, COLUMNS)


def write_json(rows: list[dict], spec: SweepSpec, path: Path) -> Path:
    def clean(v):
        if isinstance(v, float) and math.isnan(v):
            return None
        return v

    doc = {
        "spec": {
            "vehicle": spec.vehicle,
            "psis": spec.psis,
            "speeds": spec.speeds,
            "zetas": spec.zetas,
            "frictions": spec.frictions,
            "duration": spec.duration,
        },
        "trials": [{k: clean(r.get(k)) for k in COLUMNS if k in r} for r in rows],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1))
    return path
