"""``crp montecarlo``: the Monte Carlo campaigns of thesis §5.5 and §5.6.

Initial conditions are drawn uniformly from Table 5–2 (roll ±15°, pitch ±45°, yaw ±45°, incoming
speed 0.5–2.5 m/s) with ``numpy.random.default_rng(seed)``; trial ``i`` gets the ``i``-th draw and
IMU noise seed ``seed + 1 + i``, so any trial can be re-run alone and a campaign is the same on
any number of workers. Both campaigns sense as §5.5.1 does (the accelerometer at r_S by
(5.7)–(5.8), estimates equal to the truth) unless ``noise`` adds our IMU model's noise.

* **phase** (§5.5.1): no recovery, the §3.1.2 attitude and altitude controllers before and after
  the collision (``run_trial``); the flight code's Identification and Characterization nodes
  compute t_D, ê_N and the four indicators from the IMU record, and the CRI with both rule sets,
  rule set 1 only and rule set 2 only (Figure 5–9).
* **full** (§5.6.2): the same collisions flown by the SITL with the onboard process in this
  process (``sitl.studies.flight``, in-process link), with or without characterization, no ground
  ("infinite height"); a trial fails if the pipeline has not completed within 3 s of first contact.
  A successful trial flies on ``HANDBACK_WATCH`` s past the hand-back (``crp_onboard.handback``:
  the autopilot flying the hold point, then holding): how far off the wall it is then, and
  whether it touched the wall again after the recovery.

Trials that never touch the wall are counted and left out of the statistics, as the thesis does.
Trials run in worker processes (``jobs``), or on a Dask cluster given its scheduler address
(:mod:`sitl.runner`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, replace
from functools import partial

import numpy as np

from crp_onboard.messages import FINISHED, HANDED_BACK, Phase
from sitl.runner import Runner, Workers

TABLE_5_2 = {"roll": (-15.0, 15.0), "pitch": (-45.0, 45.0), "yaw": (-45.0, 45.0),
             "speed": (0.5, 2.5)}  # fmt: skip
RECOVERY_LIMIT = 3.0  # s after first contact (§5.6.2)
# The start as a real approach: the nearest bumper START_GAP from the wall at the drawn speed,
# plus a uniform share of one 200 Hz sample's travel, so that contact falls at a random instant
# within a sample (the IMU samples on a fixed clock; a start exactly on it would not)
START_GAP = 0.05  # m
SAMPLE_DT = 0.005  # s
KINDS = ("phase", "full")
# A real vehicle's collision detector has run for its whole flight before the 5 cm start: the
# flight code observes (gated: learning, unable to flag) this long of the starting state's IMU
# samples first, each with its own noise draw (sitl.studies.flight.fly's ``warmup``)
WARMUP = 2.0  # s
# How long a successful trial flies on after the hand-back starts (issue 24: ≥ 2 s), and how far
# from the wall (m, its nearest bumper) it must be then to count as "off the wall"
HANDBACK_WATCH = 2.0  # s
OFF_WALL = 0.10  # m


@dataclass(frozen=True)
class Trial:
    """One trial's inputs: everything needed to re-run it alone."""

    index: int
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    speed: float  # m/s toward the wall
    kind: str  # "phase" or "full"
    vehicle: str = "navi"
    characterization: bool = True
    noise: bool = False
    noise_seed: int = 0
    sample_phase: float = 0.0  # [0, 1): the start's share of a sample's travel (see START_GAP)
    start: str = "approach"  # "approach" (START_GAP out, real flight) or "contact" (1 mm, §3.1.3)
    law: str = ""  # recovery law (crp_onboard reorientation.law); "": pipeline.toml's
    detector: str = ""  # collision detector (identification.detector); "": pipeline.toml's
    airmode: int = -1  # the SITL's MC_AIRMODE (0 or 1); -1: params/controllers.toml's
    model: str = ""  # a calibrated model (crp gap's model.toml, sitl.gap.model); "": the file's


def draw_trials(n: int, seed: int, kind: str, vehicle: str = "navi",
                characterization: bool = True, noise: bool = False, law: str = "",
                start: str = "approach", detector: str = "",
                airmode: int = -1, model: str = "") -> list[Trial]:  # fmt: skip
    """``n`` trials of Table 5–2 from ``seed`` (``model``: a calibrated model's path, flown
    instead of the vehicle file alone; the draws are the same with and without it)."""
    if kind not in KINDS:
        raise ValueError(f"campaign kind {kind!r}: allowed {', '.join(KINDS)}")
    if airmode not in (-1, 0, 1):
        raise ValueError(f"--airmode {airmode}: allowed 0 or 1")
    if not 1 <= n <= 1_000_000:
        raise ValueError(f"--trials {n}: allowed 1 to 1000000")
    rng = np.random.default_rng(seed)
    cols = [rng.uniform(lo, hi, n) for lo, hi in TABLE_5_2.values()]
    phase = rng.uniform(0.0, 1.0, n)  # drawn after Table 5-2's: those stay as they were
    return [
        Trial(
            i,
            float(cols[0][i]),
            float(cols[1][i]),
            float(cols[2][i]),
            float(cols[3][i]),
            kind,
            vehicle,
            characterization,
            noise,
            seed + 1 + i,
            float(phase[i]),
            start,
            law,
            detector,
            airmode,
            model,
        )
        for i in range(n)
    ]


# ----- one trial -----------------------------------------------------------------------------
_CACHE: dict = {}


def _vehicle(name: str):
    from sitl.vehicle import load_vehicle

    if name not in _CACHE:
        _CACHE[name] = load_vehicle(name)
    return _CACHE[name]


def _flown(t: Trial, wall_distance: float) -> tuple:
    """(vehicle, fresh effects) of a trial: the vehicle file, or its calibrated model against
    the thesis wall at ``wall_distance`` (the model file read once per worker process)."""
    if not t.model:
        return _vehicle(t.vehicle), []
    from sitl.gap.model import load_model
    from sitl.simulator import Wall

    key = ("model", t.model)
    if key not in _CACHE:
        _CACHE[key] = load_model(t.model)
    change = _CACHE[key].change([Wall.thesis(wall_distance)], _vehicle(t.vehicle))
    return change.vehicle, change.effects


def _pipeline_params():
    """params/pipeline.toml, read once per worker process; callers copy what they change."""
    if "params" not in _CACHE:
        from crp_onboard.params import load_params

        _CACHE["params"] = load_params()
    return _CACHE["params"]


def _controllers():
    """params/controllers.toml, read once per worker process; callers copy what they change."""
    if "controllers" not in _CACHE:
        from sitl.control.gains import load_controllers

        _CACHE["controllers"] = load_controllers()
    return _CACHE["controllers"]


def _fuzzy_variants():
    """The CRI systems of Figure 5–9: both rule sets, rule set 1 only, rule set 2 only."""
    if "fuzzy" not in _CACHE:
        from crp_onboard.fuzzy import from_dict

        spec = _pipeline_params().fuzzy
        _CACHE["fuzzy"] = {
            "cri": from_dict(spec),
            "cri_rs1": from_dict(spec, rule_sets=["1"]),
            "cri_rs2": from_dict(spec, rule_sets=["2"]),
        }
    return _CACHE["fuzzy"]


def _scenario(t: Trial, duration: float):
    from sitl.scenario import CollisionScenario

    if t.start == "contact":
        return CollisionScenario.from_euler(t.roll_deg, t.pitch_deg, t.yaw_deg, t.speed,
                                            duration=duration)  # fmt: skip
    gap = START_GAP + t.sample_phase * t.speed * SAMPLE_DT
    return CollisionScenario.from_euler(t.roll_deg, t.pitch_deg, t.yaw_deg, t.speed,
                                        duration=duration, gap=gap, approach=True)  # fmt: skip


def run_phase_trial(t: Trial) -> dict:
    """§5.5.1: no recovery; Identification and Characterization on the IMU record."""
    from sitl.sensors.imu import Imu
    from sitl.studies.indicator_study import indicators_of
    from sitl.trial import run_trial

    sc = _scenario(t, 1.5)
    vehicle, effects = _flown(t, sc.wall_distance)
    imu = Imu(vehicle.imu, seed=t.noise_seed, noise=t.noise)
    r = run_trial(vehicle, sc, record_dt=0.005, imu=imu, imu_warmup=round(WARMUP / SAMPLE_DT),
                  effects=effects)  # fmt: skip
    base = _pipeline_params().identification
    identification = replace(base, detector=t.detector or base.detector)
    s = r.summary
    row = asdict(t) | {"zeta_deg": sc.zeta_deg, "collided": bool(s.get("collided"))}
    if not row["collided"]:
        return row
    row |= {
        "first_contact_time": s["first_contact_time"],
        "zeta_at_contact_deg": s["zeta_at_contact_deg"],
        "speed_at_contact": s["speed_at_contact"],
        "category": s["category"],
        "omega_xy_peak": s["omega_xy_peak"],
    }
    ind = indicators_of(r, identification)
    row |= ind
    row["detection_delay_ms"] = 1e3 * (ind["t_detect"] - s["first_contact_time"])
    x = [ind[k] for k in ("inclination_deg", "accel_xy_g", "flip_angle_deg", "omega_xy")]
    for name, system in _fuzzy_variants().items():
        row[name] = system.evaluate(x) if all(map(math.isfinite, x)) else math.nan
    return row


def run_full_trial(t: Trial, params=None, controllers=None, companion_hook=None) -> dict:
    """§5.6.2: the SITL with the onboard pipeline, no ground; success within 3 s of contact.
    ``params`` (crp_onboard PipelineParams) and ``controllers`` replace the files', and
    ``companion_hook`` goes to :func:`sitl.studies.flight.fly` (studies)."""
    from sitl.server.sitl_scenario import SitlScenario
    from sitl.studies.flight import fly

    sc = _scenario(t, RECOVERY_LIMIT + 1.0)
    sitl_sc = SitlScenario(kind="collision", vehicle=t.vehicle, description=f"trial {t.index}",
                           wall_distance=sc.wall_distance, collision=sc)  # fmt: skip
    # the files are read once per worker process; each trial flies its own copy
    params = params if params is not None else copy.deepcopy(_pipeline_params())
    if t.law:
        params.reorientation.law = t.law
    if t.detector:
        params.identification.detector = t.detector
    params.characterization.enabled = t.characterization
    params.reorientation.timeout = RECOVERY_LIMIT
    if controllers is None:
        controllers = copy.deepcopy(_controllers())
        if t.airmode >= 0:
            controllers = replace(controllers, airmode=bool(t.airmode))

    # after the recovery: when the hand-back started (s), the nearest the vehicle came to the
    # wall since (m, its bumpers' clearance), and that clearance now
    after = {"handback": math.nan, "min_gap": math.inf, "gap": math.nan}

    def done(f) -> bool:
        if math.isnan(f.first_contact):
            return f.t[-1] > 1.0  # no contact within 1 s: this trial does not collide
        last = f.status[-1] if f.status else None
        if last is not None and last.phase in HANDED_BACK and math.isnan(after["handback"]):
            after["handback"] = last.time_usec * 1e-6
        if math.isfinite(after["handback"]):
            gap = -float(f.server.sim.contact_state()[:, :, 0].max())  # δ > 0: inside
            after["gap"], after["min_gap"] = gap, min(after["min_gap"], gap)
            return f.t[-1] >= after["handback"] + HANDBACK_WATCH - 1e-9
        return (last is not None and last.phase == Phase.ABORTED) or (
            f.t[-1] > f.first_contact + RECOVERY_LIMIT + 0.05
        )

    vehicle, effects = _flown(t, sc.wall_distance)
    f = fly(sitl_sc, RECOVERY_LIMIT + HANDBACK_WATCH + 1.5, companion="inprocess",
            seed=t.noise_seed, noise=t.noise, params=params, ground=False, until=done,
            controllers=controllers, warmup=WARMUP, companion_hook=companion_hook,
            vehicle=vehicle, effects=effects)  # fmt: skip
    row = asdict(t) | {"zeta_deg": sc.zeta_deg, "collided": not math.isnan(f.first_contact)}
    if not row["collided"]:
        return row
    t_c = f.first_contact
    end = next((m for m in f.status if m.phase in FINISHED), None)
    t_end = end.time_usec * 1e-6 if end is not None else math.nan
    success = end is not None and end.phase == Phase.RECOVERED and t_end - t_c <= RECOVERY_LIMIT
    times = np.array(f.t)
    pos = f.positions
    i_c = int(np.searchsorted(times, t_c))
    i_e = min(int(np.searchsorted(times, t_end)), len(times) - 1) if success else len(times) - 1
    e_n = f.wall_normal
    moved = pos[i_e] - pos[i_c]
    row |= {
        "first_contact_time": t_c,
        "t_detect": f.detection_time(),
        "detection_delay_ms": 1e3 * (f.detection_time() - t_c),
        "cri": f.cri(),
        "success": bool(success),
        "end_phase": end.phase if end is not None else 0,
        "recovery_time": t_end - t_c if success else math.nan,
        "horizontal_drift": float(np.hypot(moved[0], moved[1])) if success else math.nan,
        # how far it ended from the wall compared with contact, along e_N (> 0: away)
        "drift_away_from_wall": float(moved @ e_n) if success else math.nan,
        "height_loss": float(moved[2]) if success else math.nan,  # NED: > 0 fell
    }
    if success:
        watched = f.t[-1] - after["handback"]
        row |= {
            "handback_time": after["handback"] - t_c,  # s after first contact
            # the wall clearance of the nearest bumper HANDBACK_WATCH s after the hand-back
            # started (NaN if the flight did not last that long) and the least since then
            "wall_gap_after_handback": after["gap"] if watched >= HANDBACK_WATCH - 1e-9
            else math.nan,
            "min_wall_gap_after_handback": after["min_gap"],
            "mode_after_handback": f.mode[-1],
            # contacts that began after the recovery completed: the wall hit again (and the
            # fastest of them, m/s: a recovery completed millimetres from the wall may end in a
            # touch at a few cm/s)
            "second_contact": any(c.t_start > t_end for c in f.server.sim.contacts),
            "second_contact_speed": max((c.v_i for c in f.server.sim.contacts
                                         if c.t_start > t_end), default=0.0),
        }  # fmt: skip
    return row


def run_trial_row(t: Trial) -> dict:
    return run_phase_trial(t) if t.kind == "phase" else run_full_trial(t)


# ----- campaigns -----------------------------------------------------------------------------
def prepare_worker(vehicle: str = "navi") -> None:
    """Ready this process for trials: the compiled kernel loaded, the vehicle and parameter
    files read into the caches (:class:`sitl.runner.Runner`'s ``prepare``: done once before
    the workers fork, they start with all of it)."""
    from sitl.server.server import _warm_kernel
    from sitl.simulator import Wall

    _warm_kernel(_vehicle(vehicle), Wall.thesis())
    _pipeline_params()
    _controllers()
    _fuzzy_variants()


def campaign_runner(jobs: int | None = None, scheduler=None, progress: bool = True,
                    vehicle: str = "navi") -> Runner:  # fmt: skip
    """A :class:`sitl.runner.Runner` for campaigns: one pool for every campaign run on it,
    its workers readied once (:func:`prepare_worker`)."""
    return Runner(Workers(jobs, scheduler), progress, prepare=partial(prepare_worker, vehicle))


def run_campaign(trials: list[Trial], jobs: int | None = None, scheduler=None,
                 progress: bool = True, runner: Runner | None = None) -> list[dict]:  # fmt: skip
    """Every trial's row, in trial order; local worker processes, or a Dask cluster
    (:mod:`sitl.runner`); on ``runner`` if given (its pool kept for the next campaign)."""
    desc = f"{trials[0].kind} campaign" if trials else "campaign"
    if runner is not None:
        return runner.map(run_trial_row, trials, desc)
    vehicle = trials[0].vehicle if trials else "navi"
    with campaign_runner(jobs, scheduler, progress, vehicle) as own:
        return own.map(run_trial_row, trials, desc)


# ----- statistics ----------------------------------------------------------------------------
def _median(values: Iterable[float]) -> float:
    v = np.array([x for x in values if x is not None and math.isfinite(x)])
    return float(np.median(v)) if v.size else math.nan


def _corr(x: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return math.nan
    return float(np.corrcoef(x[ok], y[ok])[0, 1])


def summarize(rows: list[dict]) -> dict:
    """The campaign's headline figures (those the thesis reports for the same campaign)."""
    hit = [r for r in rows if r.get("collided")]
    out: dict = {"trials": len(rows), "collided": len(hit), "not_colliding": len(rows) - len(hit)}
    if not hit:
        return out
    kind = hit[0]["kind"]
    out["median_detection_delay_ms"] = _median(r["detection_delay_ms"] for r in hit)
    out["max_detection_delay_ms"] = float(np.nanmax([r["detection_delay_ms"] for r in hit]))
    if kind == "phase":
        err = np.array([r.get("wall_normal_error_deg", math.nan) for r in hit])
        out["median_wall_normal_error_deg"] = _median(err)
        out["within_12_deg"] = float(np.mean(np.abs(err[np.isfinite(err)]) <= 12.0))
        w = np.array([r["omega_xy_peak"] for r in hit])
        for name in ("cri", "cri_rs1", "cri_rs2"):
            c = np.array([r.get(name, math.nan) for r in hit])
            out[f"corr_abs_{name}_omega_peak"] = _corr(np.abs(c), w)
        signs = {"AB": -1, "AS": -1, "TS": 1, "TB": 1}
        agree = [math.copysign(1, r["cri"]) == signs[r["category"]] for r in hit
                 if r["category"] in signs and math.isfinite(r.get("cri", math.nan))
                 and r["cri"] != 0.0]  # fmt: skip
        out["cri_sign_matches_category"] = float(np.mean(agree)) if agree else math.nan
        out["categories"] = {c: sum(r["category"] == c for r in hit) for c in
                             ("AB", "AS", "L", "TS", "TB")}  # fmt: skip
        return out
    ok = [r for r in hit if r["success"]]
    out["success_rate"] = len(ok) / len(hit)
    fail = [r for r in hit if not r["success"]]
    out["failures"] = len(fail)
    out["failures_with_zeta_above_28_deg"] = sum(r["zeta_deg"] > 28.0 for r in fail)
    # failures of detection rather than of recovery: a contact too gentle for (5.2) (the vehicle
    # flies on), and a detection before first contact (the tilt's own horizontal acceleration
    # over the threshold, ê_N from it)
    out["failures_undetected"] = sum(not math.isfinite(r["t_detect"]) for r in fail)
    out["failures_detected_before_contact"] = sum(
        math.isfinite(r["t_detect"]) and r["t_detect"] < r["first_contact_time"] for r in fail
    )
    out["median_recovery_time_s"] = _median(r["recovery_time"] for r in ok)
    out["median_horizontal_drift_m"] = _median(r["horizontal_drift"] for r in ok)
    drift = [r["horizontal_drift"] for r in ok]
    out["min_horizontal_drift_m"] = float(min(drift)) if drift else math.nan
    away = [r["drift_away_from_wall"] for r in ok]
    out["min_drift_away_from_wall_m"] = float(min(away)) if away else math.nan
    out["median_height_loss_m"] = _median(r["height_loss"] for r in ok)
    # after the hand-back (crp_onboard.handback): the share of successful recoveries at least
    # OFF_WALL from the wall HANDBACK_WATCH s after it, and the trials that hit the wall again
    gaps = [r.get("wall_gap_after_handback", math.nan) for r in ok]
    out["off_wall_after_handback_rate"] = (
        sum(g >= OFF_WALL for g in gaps if math.isfinite(g)) / len(ok) if ok else math.nan
    )
    out["median_wall_gap_after_handback_m"] = _median(gaps)
    least = [r["min_wall_gap_after_handback"] for r in ok if "min_wall_gap_after_handback" in r]
    out["min_wall_gap_after_handback_m"] = float(min(least)) if least else math.nan
    out["second_contact_trials"] = sum(bool(r.get("second_contact")) for r in ok)
    speeds = [r["second_contact_speed"] for r in ok if r.get("second_contact")]
    out["median_second_contact_speed_mps"] = _median(speeds)
    out["max_second_contact_speed_mps"] = float(max(speeds)) if speeds else 0.0
    return out
