"""The four collision response indicators of §5.3.1 over simulated collisions, per category.

The thesis tuned its fuzzy sets (the lost Figures 5–4, 5–5) on its simulator's indicator
distributions; this study gives ours. Each trial is a §3.1.2 attitude-controlled collision with
(ζ, Ẋ_C, ψ) drawn uniformly from ``zeta`` × ``speed`` × ``psi`` (seeded), sensed as §5.5.1 does:
the IMU at r_S by (5.7)–(5.8), noise-free, and every estimate equal to its true value. The flight
code's own Identification and Characterization nodes compute the indicators; the response
category is the simulator's (§3.4). The result feeds the sets in params/pipeline.toml.

Run it with ``crp study indicators [--trials 400] [--seed 1] [--jobs N] [--csv out.csv]``.
"""

from __future__ import annotations

import math

import numpy as np

from crp_onboard import topics
from crp_onboard.bus import Bus
from crp_onboard.characterization import CollisionCharacterization
from crp_onboard.identification import CollisionIdentification
from crp_onboard.messages import Sample
from crp_onboard.params import CharacterizationParams, IdentificationParams
from sitl.runner import Workers, run_map
from sitl.scenario import CollisionScenario
from sitl.sensors.imu import Imu
from sitl.studies.tables import write_csv
from sitl.trial import run_trial
from sitl.vehicle import load_vehicle

CATEGORIES = ("AB", "AS", "L", "TS", "TB")
NAMES = ("inclination_deg", "accel_xy_g", "flip_angle_deg", "omega_xy")


class _Keep:
    """Stands in for the fuzzy system: keeps the crisp inputs, returns 0."""

    def __init__(self):
        self.inputs: tuple | None = None

    def evaluate(self, x):
        self.inputs = tuple(x)
        return 0.0


def indicators_of(result, identification: IdentificationParams | None = None) -> dict:
    """t_D and the four indicators the flight code computes from a trial's IMU record."""
    bus = Bus()
    node = CollisionIdentification(bus, identification or IdentificationParams())
    keep = _Keep()
    CollisionCharacterization(bus, CharacterizationParams(), keep)
    detected = []
    bus.subscribe(topics.COLLISION_DETECTED, detected.append)
    imu = result.imu
    warm = imu.get("warmup_accel", np.zeros((0, 3)))
    t0 = round(imu["t"][0] * 1e6)
    for k in range(len(warm)):  # the flight up to the start: observed, as while gated
        t_us = t0 - round((len(warm) - k) * 1e6 * (imu["t"][1] - imu["t"][0]))
        node.observe(Sample(t_us, warm[k], imu["warmup_gyro"][k], result.quaternion[0]))
    for k in range(len(imu["t"])):
        t_us = round(imu["t"][k] * 1e6)
        bus.publish(
            topics.SAMPLE, Sample(t_us, imu["accel"][k], imu["gyro"][k], result.quaternion[k])
        )
        bus.spin()
        if keep.inputs is not None:
            break
    out = {"t_detect": detected[0].time_usec * 1e-6 if detected else math.nan}
    values = keep.inputs or (math.nan,) * 4
    out.update(dict(zip(NAMES, values, strict=True)))
    if detected:
        e = detected[0].wall_normal
        # signed angle from the true e_N = −X to ê_N about NED z (down), as yaw is signed:
        # positive clockwise seen from above; atan2((e_N × ê_N)_z, e_N · ê_N)
        true = np.array([-1.0, 0.0, 0.0])
        cross_z = true[0] * e[1] - true[1] * e[0]
        out["wall_normal_error_deg"] = math.degrees(math.atan2(cross_z, float(true @ e)))
        out["wall_normal_x"], out["wall_normal_y"] = float(e[0]), float(e[1])
    return out


def _one(args) -> dict:
    vehicle_name, zeta, speed, psi = args
    vehicle = load_vehicle(vehicle_name)
    sc = CollisionScenario(zeta_deg=zeta, speed=speed, psi_deg=psi)
    r = run_trial(vehicle, sc, record_dt=0.005, imu=Imu(vehicle.imu, seed=None, noise=False))
    row = {"zeta_deg": zeta, "speed": speed, "psi_deg": psi} | {
        "category": r.summary.get("category", "none"),
        "omega_xy_peak": r.summary.get("omega_xy_peak", math.nan),
        "first_contact_time": r.summary.get("first_contact_time", math.nan),
    }
    return row | indicators_of(r)


def draw(trials: int, seed: int, zeta=(-40.0, 40.0), speed=(0.5, 2.5), psi=(-45.0, 45.0)):
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [rng.uniform(*zeta, trials), rng.uniform(*speed, trials), rng.uniform(*psi, trials)]
    )


def run(trials: int, seed: int, vehicle: str = "navi", jobs: int | None = None,
        scheduler=None, progress: bool = True) -> list[dict]:  # fmt: skip
    """One row per drawn collision (seeded by ``seed``, recorded in each row)."""
    tasks = [(vehicle, *map(float, row)) for row in draw(trials, seed)]
    rows = run_map(_one, tasks, "indicator study", Workers(jobs, scheduler), progress)
    return [row | {"seed": seed} for row in rows]


def report(rows: list[dict]) -> str:
    lines = [f"{'category':<9}{'n':>4}  " + "  ".join(f"{n:>26}" for n in NAMES)]
    lines.append(" " * 15 + "  ".join(f"{'p10 / p50 / p90':>26}" for _ in NAMES))
    for cat in CATEGORIES:
        sel = [r for r in rows if r["category"] == cat and not math.isnan(r["omega_xy"])]
        if not sel:
            continue
        cells = []
        for n in NAMES:
            v = np.array([r[n] for r in sel])
            p10, p50, p90 = np.percentile(v, [10, 50, 90])
            cells.append(f"{p10:8.2f} /{p50:8.2f} /{p90:8.2f}")
        lines.append(f"{cat:<9}{len(sel):>4}  " + "  ".join(f"{c:>26}" for c in cells))
    det = np.array([r["t_detect"] - r["first_contact_time"] for r in rows
                    if not math.isnan(r["t_detect"])])  # fmt: skip
    if det.size:
        lines.append(f"time to detection t_D - t_C: median {1e3 * np.median(det):.1f} ms, "
                     f"max {1e3 * det.max():.1f} ms over {det.size} detected")  # fmt: skip
    return "\n".join(lines)


def run_cli(args) -> int:
    """``crp study indicators``."""
    rows = run(args.trials, args.seed, args.vehicle, args.jobs, args.scheduler)
    print(report(rows))
    if args.csv:
        print(f"wrote {write_csv(rows, args.csv)}")
    return 0
